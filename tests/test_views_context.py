"""Context road users in the views (issue 31, deliverable 4): the rendered views and the rerun
recording show the replayed pedestrians and vehicles where they are at each step and nothing
where they have vanished; without context every view and recording is what it was before.

The digests below were computed on the code before context existed in the views (commit
9a4f15a, this machine's EGL/llvmpipe): a run without context must still give those bytes."""

from __future__ import annotations

import hashlib
import json
import math
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun as rr

import pedmujoco.views.gl as G
from pedmujoco.envs.episode import run_episode
from pedmujoco.envs.policy import ConstantPolicy, RandomPolicy
from pedmujoco.views import render as R
from pedmujoco.views.camera import segment_centroid
from pedmujoco.views.record import record_rollouts, rollout_name
from pedmujoco.world.context import KIND_PED, KIND_VEH, ContextReplay
from pedmujoco.world.scene import CONTEXT_RGBA, CrossingScene

RENDER_DIGESTS = ("fbd38d64b4198f1fb6206ab92d4fb7cca24fc0923ef8eb896d13eb5c0eda2776",
                  "eec3c1bc888ca25ddad4a1c07afcf499aae62f589b7afbc6de265c1911430f6b")
"""sha256 of the three views of states 0, n/2 and n of each no-context trace, 160x120, labelled."""
RECORD_DIGEST = "d7f9fa2cc21b081523a35900e60d88c11697f36cf5a4e855aadb8a157284c21e"
"""sha256 of every value the recorder logs (entity, static flag, component, values) and every
time it sets, in order, for the two no-context traces (the blueprint's random ids left out)."""


def _needs_gl() -> None:
    try:
        G.make_renderer(CrossingScene().model, 32, 24).close()
    except G.GLUnavailable as e:
        pytest.skip(f"no OpenGL backend on this machine, nothing can be rendered: {e}")


@pytest.fixture(scope="module")
def plain_traces():
    return [run_episode(RandomPolicy("VC", seed=4), seed=4),
            run_episode(ConstantPolicy("NC", ped_speed=2.0, veh_accel=2.0), seed=5)]


def _render_digest(trace) -> str:  # type: ignore[no-untyped-def]
    h = hashlib.sha256()
    with R.EpisodeRenderer(trace, 160, 120) as r:
        for k in (0, trace.n_steps // 2, trace.n_steps):
            h.update(r.frame(k, ("top", "pedestrian", "driver")).tobytes())
    return h.hexdigest()


def logged_calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[object, ...]]:
    """Every data value the recorder logs and every time it sets, in order (filled while the
    patch holds); the blueprint's entities (random view ids) are left out."""
    calls: list[tuple[object, ...]] = []
    log, set_time = rr.RecordingStream.log, rr.RecordingStream.set_time

    def spy_log(self, path, *objs, static=False, **kw):  # type: ignore[no-untyped-def]
        for o in (objs if path.startswith(("world/", "rollout_")) else ()):
            for b in o.as_component_batches():
                calls.append((path, static, str(b.component_descriptor()),
                              json.dumps(b.as_arrow_array().to_pylist(), default=str)))
        return log(self, path, *objs, static=static, **kw)

    def spy_time(self, timeline, **kw):  # type: ignore[no-untyped-def]
        calls.append(("time", timeline, json.dumps(kw, default=str)))
        return set_time(self, timeline, **kw)

    monkeypatch.setattr(rr.RecordingStream, "log", spy_log)
    monkeypatch.setattr(rr.RecordingStream, "set_time", spy_time)
    return calls


def test_views_without_context_are_the_pixels_of_before(plain_traces):
    _needs_gl()
    assert all(t.context is None for t in plain_traces)
    assert tuple(_render_digest(t) for t in plain_traces) == RENDER_DIGESTS


def test_recording_without_context_logs_the_values_of_before(plain_traces, tmp_path, monkeypatch):
    calls = logged_calls(monkeypatch)
    record_rollouts(plain_traces, tmp_path / "plain.rrd")
    assert not any("/context" in str(c[0]) for c in calls)
    assert hashlib.sha256(json.dumps(calls).encode()).hexdigest() == RECORD_DIGEST


# --------------------------------------------------------------------------- with context
T = 250  # steps of the hand-made replay (25 s), longer than any episode (20 s)
PED_XY, VEH_XY = (5.0, 3.0), (-8.0, 4.5)  # m: a context pedestrian on the far pavement, a parked car
VANISH = 5  # the pedestrian's log ends after step 4


def _context() -> ContextReplay:
    """Track 0 a pedestrian standing at PED_XY until its log ends (step 4), track 1 a car parked
    at VEH_XY throughout, track 2 a pedestrian walking along the near pavement who appears at
    step 10, is lost from step 15 and found again from step 20 to 30."""
    pos = np.zeros((T, 3, 2))
    pos[:, 0], pos[:, 1] = PED_XY, VEH_XY
    pos[:, 2, 0], pos[:, 2, 1] = 12.0 - 0.13 * np.arange(T), -4.0
    valid = np.ones((T, 3), dtype=bool)
    valid[VANISH:, 0] = False
    valid[:, 2] = False
    valid[10:15, 2] = valid[20:31, 2] = True
    return ContextReplay.make([KIND_PED, KIND_VEH, KIND_PED], pos, 0.1, valid=valid,
                              heading=np.full((T, 3), 0.5))


@pytest.fixture(scope="module")
def ctx_trace():
    return run_episode(ConstantPolicy("NC"), seed=1, context=_context())


def test_the_trace_carries_each_body_where_it_is_per_state(ctx_trace):
    c = ctx_trace.context
    assert c.pos.shape == (ctx_trace.n_steps + 1, 3, 2)
    assert c.kind.tolist() == [KIND_PED, KIND_VEH, KIND_PED]
    assert c.valid[:VANISH, 0].all() and not c.valid[VANISH:, 0].any() and c.valid[:, 1].all()
    np.testing.assert_allclose(c.pos[0, :2], [PED_XY, VEH_XY])
    np.testing.assert_allclose(c.pos[12, 2], [12.0 - 0.13 * 12, -4.0])
    assert "context_collision" in ctx_trace.outcome


class _Recording(ConstantPolicy):
    """A constant policy that keeps the observations it is given."""

    def __init__(self) -> None:
        super().__init__("VMC", ped_speed=1.0, gaze=0.3)
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def act(self, obs_ped, obs_veh, deterministic=True):  # type: ignore[no-untyped-def]
        self.seen.append((obs_ped.copy(), obs_veh.copy()))
        return super().act(obs_ped, obs_veh, deterministic)


def test_a_policy_without_context_sees_what_it_saw_without_the_crowd():
    # K = 0: the crowd is simulated (it collides) but not observed; the context's draws come
    # last, so until a hit the episode is the one without the crowd, observation for observation.
    far = ContextReplay.make([KIND_PED], np.tile([[[-30.0, 6.0]]], (T, 1, 1)), 0.1)  # never in the way
    with_crowd, alone = _Recording(), _Recording()
    tr = run_episode(with_crowd, seed=3, context=far)
    plain = run_episode(alone, seed=3)
    assert len(with_crowd.seen) == len(alone.seen) > 5 and not tr.outcome["context_collision"]
    for (p1, v1), (p2, v2) in zip(with_crowd.seen, alone.seen, strict=True):
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(v1, v2)  # the driver's own features only, the same values
    for name in ("ped_x", "ped_y", "veh_x", "veh_speed", "veh_x_est"):
        np.testing.assert_array_equal(getattr(tr, name), getattr(plain, name))


def _top_pixels(renderer: R.EpisodeRenderer, k: int, geom: str) -> tuple[int, float, float]:
    scene, r = renderer.scene, renderer.renderer
    R.place(scene, renderer.trace, k)
    r.enable_segmentation_rendering()
    try:
        r.update_scene(scene.data, camera="top_view")
        seg = r.render().copy()
    finally:
        r.disable_segmentation_rendering()
    gid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    c = segment_centroid(seg, gid)
    return (0, math.nan, math.nan) if c is None else (c[2], c[0], c[1])


def test_top_view_draws_a_context_pedestrian_where_it_is_and_nothing_once_it_vanished(ctx_trace):
    _needs_gl()
    w, h = 320, 240
    with R.EpisodeRenderer(ctx_trace, w, h) as r:
        cam = mujoco.mj_name2id(r.scene.model, mujoco.mjtObj.mjOBJ_CAMERA, "top_view")
        height, fovy = float(r.scene.model.cam_pos[cam][2]), float(r.scene.model.cam_fovy[cam])
        f = (h / 2) / math.tan(math.radians(fovy) / 2)  # px; image right = +x, image up = +y
        depth = height - r.scene.dims.ped_height / 2  # m, to the capsule's middle
        u, v = w / 2 + f * PED_XY[0] / depth, h / 2 - f * PED_XY[1] / depth
        n, cu, cv = _top_pixels(r, 2, "context_ped_0_body")
        assert n > 5 and abs(cu - u) < 1.5 and abs(cv - v) < 1.5, (n, cu, cv, u, v)
        assert _top_pixels(r, VANISH, "context_ped_0_body")[0] == 0  # vanished: not drawn
        assert _top_pixels(r, ctx_trace.n_steps, "context_ped_0_body")[0] == 0
        assert _top_pixels(r, VANISH, "context_veh_0_body")[0] > 5 * n  # the parked car stays
        # In colour too: the pedestrian's cyan, the car's violet, at their places.
        assert _cyan(r.view(2, "top")[int(v), int(u)])
        assert not _cyan(r.view(VANISH, "top")[int(v), int(u)])


def _rgb(rgba: tuple[float, ...]) -> np.ndarray:
    return (255 * np.asarray(rgba[:3])).astype(int)


def _cyan(px: np.ndarray) -> bool:
    """A context pedestrian's colour (CONTEXT_RGBA, cyan) under any of the scene's lighting:
    green and blue well above red; the pavement, the road, the grass and the agents are not."""
    r, g, b = (int(c) for c in px[:3])
    assert _rgb(CONTEXT_RGBA[KIND_PED]).argmin() == 0  # the colour this tells apart is cyan
    return g > r + 80 and b > r + 80


def test_the_driver_view_sees_the_context_and_near_objects_are_not_clipped(ctx_trace):
    _needs_gl()
    with R.EpisodeRenderer(ctx_trace, 160, 120) as r:
        plain = CrossingScene()
        assert r.scene.model.stat.extent == pytest.approx(plain.model.stat.extent)
        # The driver sees the road right in front of it (the plain scene's near plane).
        img = r.view(0, "driver", overlays=False)
        assert len(np.unique(img[-20:].reshape(-1, 3), axis=0)) > 3


# --------------------------------------------------------------------------- rerun
_CHUNK = re.compile(r"with (\d+) rows .*? - (/\S+) - data columns: \[([^\]]*)\]")


def _chunks(path: Path, *extra: str) -> str:
    exe = Path(sys.executable).with_name("rerun")
    if not exe.exists():
        pytest.skip("rerun CLI (from rerun-sdk) not found next to the interpreter")
    return subprocess.run([str(exe), "rrd", "print", *extra, str(path)], capture_output=True, text=True,
                          timeout=120, check=True).stdout


def test_recording_has_one_entity_per_context_body_and_one_row_per_state_it_exists(ctx_trace, tmp_path):
    rrd = record_rollouts([ctx_trace, run_episode(ConstantPolicy("NC"), seed=2)], tmp_path / "ctx.rrd")
    shown: dict[str, int] = defaultdict(int)
    cleared: dict[str, int] = defaultdict(int)
    for n, entity, columns in _CHUNK.findall(_chunks(rrd)):
        if "/context/" in entity:
            (cleared if "Clear:" in columns else shown)[entity] += int(n)
            assert "Clear:" in columns or ("Points3D" in columns) == ("pedestrian_" in entity), columns
    c = ctx_trace.context
    p = f"/{rollout_name(0)}/context"
    names = [f"{p}/pedestrian_000", f"{p}/vehicle_000", f"{p}/pedestrian_001"]
    assert sorted(shown) == sorted(names)  # nothing for the rollout without context
    for j, e in enumerate(names):
        assert shown[e] == int(c.valid[:, j].sum()), e
        vanished = int((c.valid[:-1, j] & ~c.valid[1:, j]).sum())  # cleared where its log stops
        assert cleared.get(e, 0) == vanished, e
    assert shown[names[0]] == VANISH and cleared[names[0]] == 1 and cleared[names[2]] == 2


def test_the_blueprint_shows_the_context_of_the_rollouts_that_have_one(ctx_trace, tmp_path, monkeypatch):
    queries: list[str] = []
    log = rr.RecordingStream.log

    def spy(self, path, *objs, **kw):  # type: ignore[no-untyped-def]
        if path.endswith("/ViewContents"):
            for o in objs:
                for b in o.as_component_batches():
                    queries.extend(q for qs in [b.as_arrow_array().to_pylist()] for q in qs)
        return log(self, path, *objs, **kw)

    monkeypatch.setattr(rr.RecordingStream, "log", spy)
    record_rollouts([ctx_trace, run_episode(ConstantPolicy("NC"), seed=2)], tmp_path / "bp.rrd")
    # The top-down and the gaze view of rollout 0; nothing for rollout 1, which has no context.
    assert queries.count(f"+ /{rollout_name(0)}/context/**") == 2
    assert not any(f"{rollout_name(1)}/context" in q for q in queries)


def test_recording_logs_each_body_where_the_trace_has_it(ctx_trace, tmp_path, monkeypatch):
    calls = logged_calls(monkeypatch)
    record_rollouts([ctx_trace], tmp_path / "ctx.rrd")
    p = f"{rollout_name(0)}/context/pedestrian_001"
    logged = [json.loads(str(c[3]))[0] for c in calls if c[0] == p and c[2] == "Points3D:positions"]
    c = ctx_trace.context
    expect = [[*c.pos[k, 2], ctx_trace.config.dims.ped_height / 2] for k in np.flatnonzero(c.valid[:, 2])]
    np.testing.assert_allclose(logged, expect, atol=1e-5)


def test_the_live_env_render_draws_the_replayed_crowd_and_not_the_vanished():
    _needs_gl()
    from dataclasses import replace as _replace

    from pedmujoco.envs.env import PED, VEH, CrossingEnv
    from pedmujoco.sim.config import SimConfig

    w, h = 320, 240
    env = CrossingEnv("NC", _replace(SimConfig(), context_k=1), render_mode="rgb_array", render_view="top",
                      render_width=w, render_height=h)
    plain = CrossingEnv("NC", render_mode="rgb_array", render_view="top", render_width=w, render_height=h)
    env.reset(seed=1, options={"context": _context()})
    plain.reset(seed=1)
    cam = CrossingScene().model.camera("top_view")
    f = (h / 2) / math.tan(math.radians(float(cam.fovy[0])) / 2)
    depth = float(cam.pos[2]) - CrossingScene().dims.ped_height
    u, v = int(w / 2 + f * PED_XY[0] / depth), int(h / 2 - f * PED_XY[1] / depth)
    assert _cyan(env.render()[v, u])
    assert not _cyan(plain.render()[v, u])  # without the crowd: the pavement
    for _ in range(VANISH):
        env.step({a: env.action_space(a).sample() * 0 for a in env.agents if a in (PED, VEH)})
    assert not _cyan(env.render()[v, u])  # its log has ended: not drawn
    env.close()
    plain.close()


def test_a_replay_shorter_than_the_episode_is_absent_after_its_end():
    short = ContextReplay.make([KIND_VEH], np.tile([[[-8.0, 4.5]]], (10, 1, 1)), 0.1)  # 1 s of log
    rows = short.at_steps([0, 9, 10, 40])
    assert rows.valid[:, 0].tolist() == [True, True, False, False]
    np.testing.assert_allclose(rows.pos[1, 0], [-8.0, 4.5])
    tr = run_episode(ConstantPolicy("NC"), seed=1, context=short)
    assert tr.context.valid[:10, 0].all() and not tr.context.valid[10:, 0].any()


def test_the_views_command_replays_the_pairs_crowd_unless_told_not_to(tmp_path: Path) -> None:
    """``python -m training.views ... --data v2.csv --pair ID``: the pair's context pedestrian,
    standing on the lane centre 1.75 m ahead of a vehicle that keeps its 5-10 m/s (the
    constant demo policy), is in the episode and is hit; ``--no-context`` replays the pair alone."""
    from conftest import standing_context_pairs

    from data.canonical.load import make_set, write_set
    from training.views import build_parser, episodes_from_args

    data = tmp_path / "crowd.csv"
    pairs = standing_context_pairs(12, 0, 1.75, (5.0, 10.0), (12.0, 25.0), (-4.0, 4.0), (-5.0, -3.0))
    write_set(make_set(pairs, "synthetic", 0.1), data)
    argv = ["record", "--demo-policy", "constant", "--variant", "NC", "--data", str(data), "--pair", "p3",
            "--rrd", str(tmp_path / "o.rrd")]
    with_crowd = episodes_from_args(build_parser().parse_args(argv))[0]
    alone = episodes_from_args(build_parser().parse_args([*argv, "--no-context"]))[0]
    assert with_crowd.context is not None and with_crowd.context.n_peds == 1
    assert with_crowd.outcome["context_collision"] and with_crowd.n_steps < alone.n_steps
    assert alone.context is None and "context_collision" not in alone.outcome
