"""rerun recordings, read back with rerun's own reader (its CLI: the 0.41 Python SDK
has no .rrd reader, docs/design.md "rerun files")."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import pedmujoco.views.gl as G
from pedmujoco.envs.episode import run_episode
from pedmujoco.envs.policy import ConstantPolicy, RandomPolicy
from pedmujoco.sim.batch import SimConfig
from pedmujoco.views.record import record_rollouts, rollout_name
from pedmujoco.world.scene import CrossingScene

_CHUNK = re.compile(r"with (\d+) rows .*? - (/\S+) - ")


def _rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return str(exe)
    found = shutil.which("rerun")
    if found is None:
        pytest.skip("rerun CLI (from rerun-sdk) not found next to the interpreter or on PATH")
    return found


def _rrd_print(path: Path, *extra: str) -> str:
    out = subprocess.run([_rerun_cli(), "rrd", "print", *extra, str(path)], capture_output=True,
                         text=True, timeout=120, check=True)
    return out.stdout


def _rows_per_entity(path: Path) -> dict[str, int]:
    rows: dict[str, int] = defaultdict(int)
    for n, entity in _CHUNK.findall(_rrd_print(path)):
        rows[entity] += int(n)
    return dict(rows)


@pytest.fixture(scope="module")
def traces():
    # Two rollouts of different lengths: a gaze variant (beliefs with uncertainty, gaze)
    # and a fast constant one.
    return [run_episode(RandomPolicy("VC", seed=4), seed=4),
            run_episode(ConstantPolicy("NC", ped_speed=2.0, veh_accel=2.0), seed=5)]


def test_recording_reads_back_with_every_entity_and_one_row_per_step(traces, tmp_path):
    assert traces[0].n_steps != traces[1].n_steps
    rrd = record_rollouts(traces, tmp_path / "out.rrd")
    subprocess.run([_rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, timeout=120, check=True)
    rows = _rows_per_entity(rrd)
    for i, tr in enumerate(traces):
        p = "/" + rollout_name(i)
        states = tr.n_steps + 1
        for e in ("pedestrian/true", "pedestrian/path", "vehicle/true", "vehicle/path",
                  "pedestrian/belief_of_vehicle", "pedestrian/belief_of_vehicle/interval_2sd",
                  "vehicle/belief_of_pedestrian", "pedestrian/gaze_ray",
                  "plots/belief/veh_x_mean_m", "plots/belief/veh_x_sd_m", "plots/gaze/eccentricity_deg"):
            assert rows.get(f"{p}/{e}") == states, (e, rows.get(f"{p}/{e}"), states)
        # Rewards: one per step. Actions: one per step while the agent is in the episode.
        for term in tr.ped_terms:
            assert rows[f"{p}/plots/reward/pedestrian/{term}"] == tr.n_steps
        for term in tr.veh_terms:
            assert rows[f"{p}/plots/reward/vehicle/{term}"] == tr.n_steps
        live_ped = int((~(tr.ped_action[:, 0] != tr.ped_action[:, 0])).sum())  # not NaN
        assert rows[f"{p}/plots/actions/pedestrian/speed_mps"] == live_ped > 0
        assert rows[f"{p}/params"] == 1 and rows[f"{p}/params/values"] == 1
    assert rows["/world/site/road"] == 1
    # Frames were not asked for.
    assert not any(e.endswith("/eye") for e in rows)


def test_each_rollout_has_its_own_timeline(traces, tmp_path):
    rrd = record_rollouts(traces, tmp_path / "out.rrd")
    second = _rrd_print(rrd, "-vv", "--entity", f"/{rollout_name(1)}/pedestrian/true")
    timelines = set(re.findall(r"index_name: (\w+)", second))
    assert rollout_name(1) in timelines
    assert rollout_name(0) not in timelines


def test_frames_are_recorded_when_gl_works(traces, tmp_path):
    try:
        G.make_renderer(CrossingScene().model, 32, 24).close()
    except G.GLUnavailable as e:
        pytest.skip(f"no OpenGL backend here, frames cannot be rendered: {e}")
    short = run_episode(ConstantPolicy("NC"), seed=6, config=SimConfig(max_time=1.0))  # 10 steps
    rows = _rows_per_entity(record_rollouts([short], tmp_path / "f.rrd", frames=True))
    p = "/" + rollout_name(0)
    assert rows[f"{p}/pedestrian/eye"] == rows[f"{p}/driver/eye"] == short.n_steps + 1
    # With frames the blueprint's gaze view is the rendered eye camera.
    full = _rrd_print(tmp_path / "f.rrd", "-vvv")
    assert "pedestrian gaze (eye camera)" in full and "following the pedestrian" not in full


def test_no_gl_still_writes_the_recording_and_warns_once(traces, tmp_path, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("no display")

    monkeypatch.setattr(G.mujoco, "Renderer", broken)
    monkeypatch.setattr(G, "_warned", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rrd = record_rollouts(traces, tmp_path / "nogl.rrd", frames=True)
    assert len([w for w in caught if "rendering disabled" in str(w.message)]) == 1
    rows = _rows_per_entity(rrd)
    assert rows[f"/{rollout_name(0)}/pedestrian/true"] == traces[0].n_steps + 1
    assert not any(e.endswith("/eye") for e in rows)


def test_trace_rewards_are_the_env_rewards_and_nc_beliefs_are_the_truth():
    """The trace is the env's episode: its reward terms add up to what CrossingEnv.step
    returned to each agent, and without noise (NC) the beliefs are the true states."""
    from pedmujoco.envs.env import PED, VEH, CrossingEnv

    policy = RandomPolicy("NC", seed=7)
    tr = run_episode(policy, seed=7)
    env, replay = CrossingEnv("NC"), RandomPolicy("NC", seed=7)
    last, _ = env.reset(seed=7)
    returns = {PED: 0.0, VEH: 0.0}
    while env.agents:
        a_ped, a_veh = replay.act(last[PED][None], last[VEH][None])
        acts = {PED: a_ped[0], VEH: a_veh[0]}
        obs, rew, *_ = env.step({a: acts[a] for a in env.agents})
        last.update(obs)  # an agent that left keeps its last observation
        for a, r in rew.items():
            returns[a] += r
    assert math.isclose(tr.ped_return(), returns[PED], abs_tol=1e-9)
    assert math.isclose(tr.veh_return(), returns[VEH], abs_tol=1e-9)
    assert np.allclose(tr.veh_x_est, tr.veh_x) and np.all(tr.veh_x_var == 0)
    assert np.allclose(tr.ped_est[:, 0], tr.ped_x) and np.allclose(tr.ped_est[:, 1], tr.ped_y)


def test_noisy_variant_has_uncertain_beliefs_and_a_mismatched_variant_is_refused():
    tr = run_episode(ConstantPolicy("VC"), seed=2)
    assert np.all(tr.veh_x_var > 0) and np.all(tr.ped_var[:, :2] > 0)
    with pytest.raises(ValueError, match="does not match"):
        run_episode(ConstantPolicy("VC"), "NC", seed=2)


def test_recording_opens_with_the_blueprint(traces, tmp_path):
    # `rerun rrd print` lists the blueprint store beside the recording; -vvv prints its views:
    # per rollout a tab with the top-down view, the gaze view and six time series (speeds,
    # three belief plots with their sd, gaze, reward terms) on that rollout's entities.
    rrd = record_rollouts(traces, tmp_path / "bp.rrd")
    summary = _rrd_print(rrd)
    assert "Blueprint" in summary and "/viewport" in summary
    full = _rrd_print(rrd, "-vvv")
    assert full.count("TimeSeries") == 6 * len(traces)
    for name in ("top-down", "pedestrian gaze", "speeds (m/s)", "reward terms", "belief of the vehicle x",
                 "belief of the vehicle speed", "belief of the pedestrian x, y"):
        assert full.count(name) == len(traces), name
    for i in range(len(traces)):
        p = rollout_name(i)
        for query in (f"/{p}/pedestrian/**", f"/{p}/vehicle/**", f"/{p}/plots/state/ped_speed_mps",
                      f"/{p}/plots/belief/veh_x_*"):
            assert query in full, query
