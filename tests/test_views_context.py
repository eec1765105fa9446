"""Context road users in the views (issue 31, deliverable 4): the rendered views and the rerun
recording show the replayed pedestrians and vehicles where they are at each step and nothing
where they have vanished; without context every view and recording is what it was before.

The digests below were computed on the code before context existed in the views (commit
9a4f15a, this machine's EGL/llvmpipe): a run without context must still give those bytes."""

from __future__ import annotations

import hashlib
import json
import math

import mujoco
import numpy as np
import pytest
import rerun as rr

import pedmujoco.views.gl as G
from pedmujoco.envs.episode import run_episode
from pedmujoco.envs.policy import ConstantPolicy, RandomPolicy
from pedmujoco.views import render as R
from pedmujoco.views.camera import segment_centroid
from pedmujoco.views.record import record_rollouts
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
    pos = np.zeros((T, 2, 2))
    pos[:, 0], pos[:, 1] = PED_XY, VEH_XY
    valid = np.ones((T, 2), dtype=bool)
    valid[VANISH:, 0] = False
    return ContextReplay.make([KIND_PED, KIND_VEH], pos, 0.1, valid=valid, heading=np.full((T, 2), 0.5))


@pytest.fixture(scope="module")
def ctx_trace():
    return run_episode(ConstantPolicy("NC"), seed=1, context=_context())


def test_the_trace_carries_each_body_where_it_is_per_state(ctx_trace):
    c = ctx_trace.context
    assert c.pos.shape == (ctx_trace.n_steps + 1, 2, 2) and c.kind.tolist() == [KIND_PED, KIND_VEH]
    assert c.valid[:VANISH, 0].all() and not c.valid[VANISH:, 0].any() and c.valid[:, 1].all()
    np.testing.assert_allclose(c.pos[0], [PED_XY, VEH_XY])
    assert "context_collision" in ctx_trace.outcome
    # The agents are the same episode as without context (its draws come last; K = 0: not observed).
    plain = run_episode(ConstantPolicy("NC"), seed=1)
    for name in ("ped_x", "ped_y", "veh_x", "veh_speed"):
        np.testing.assert_array_equal(getattr(ctx_trace, name), getattr(plain, name))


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
        img = r.view(2, "top")
        assert np.abs(img[int(v), int(u)].astype(int) - _rgb(CONTEXT_RGBA[KIND_PED])).max() < 60
        assert np.abs(r.view(VANISH, "top")[int(v), int(u)].astype(int) - img[int(v), int(u)]).max() > 60


def _rgb(rgba: tuple[float, ...]) -> np.ndarray:
    return (255 * np.asarray(rgba[:3])).astype(int)


def test_the_driver_view_sees_the_context_and_near_objects_are_not_clipped(ctx_trace):
    _needs_gl()
    with R.EpisodeRenderer(ctx_trace, 160, 120) as r:
        plain = CrossingScene()
        assert r.scene.model.stat.extent == pytest.approx(plain.model.stat.extent)
        # The driver sees the road right in front of it (the plain scene's near plane).
        img = r.view(0, "driver", overlays=False)
        assert len(np.unique(img[-20:].reshape(-1, 3), axis=0)) > 3
