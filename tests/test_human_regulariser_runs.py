"""Trained runs with the human regulariser (issue 32): lambda 0 is today's run, a large lambda
moves both agents towards BC, the VMC constraints hold, the run is where it learns and resumes.

What could be wrong and is checked here: lambda 0 (with a BC folder named) changing a run or
leaving SB3's code path; the term not reaching the actors through the trainer's learners (the
vehicle's learns in a child process by default); the regularised VMC pedestrian changing
speed mid-step or the driver's acceleration no longer low-passed; one and two learner
processes, or a resume, giving another regularised run; runs saved before the settings not
loading. The loss's parts are tests/test_human_regulariser.py.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import tiny_config
from stable_baselines3.common.buffers import ReplayBuffer

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import BatchSim
from tests.test_reliability_training import assert_same_models
from training.loader import load_run
from training.sac.hr_targets import BC_DIMS, BCTargets
from training.sac.launch import resume_run, start_run
from training.sac.trainer import Trainer

BC = Path(__file__).resolve().parents[1] / "models" / "dut" / "BC"
"""DUT's published BC, on the default site the runs train in (another site). Not CQUT's: its
driver net, fitted on slow vehicles near the crossing, extrapolates to -5 or +3 m/s^2 in a
third of the default site's start states (docs/training.md "Human regulariser")."""
LONG = dict(variant="VMC", steps=1920, seed=3, learning_rate=3e-3)
"""About 230 gradient steps per model: enough for the term to show on held states."""
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones")
# One worker runs this module (pyproject: --dist loadgroup): its three trained runs (about
# 40 s) are a module fixture, which each xdist worker running one of its tests would train again.
pytestmark = pytest.mark.xdist_group("hr_runs")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Trainer]:
    """The same seed trained without the option, with lambda 0 and a BC folder, and with lambda 10."""
    root = tmp_path_factory.mktemp("hr_runs")
    out = {}
    for name, extra in (("plain", {}), ("zero", {"hr_lambda": 0.0, "hr_bc": str(BC)}),
                        ("large", {"hr_lambda": 10.0, "hr_bc": str(BC)})):
        tr = start_run(tiny_config(**LONG, **extra), root / name)
        tr.run()
        out[name] = tr
    return out


def _progress(run: Path) -> list[dict[str, str]]:
    """progress.csv without its clocks (wall and CPU seconds differ between any two runs)."""
    with open(run / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("wall_s", "cpu_s")} for r in csv.DictReader(f)]


def _same_buffers(a: Trainer, b: Trainer, names: tuple[str, ...] = BUFFER_ARRAYS) -> None:
    for agent in (PED, VEH):
        ba, bb = a.models[agent].replay_buffer, b.models[agent].replay_buffer
        assert ba.pos == bb.pos and ba.full == bb.full
        for name in names:
            assert np.array_equal(getattr(ba, name), getattr(bb, name)), (agent, name)


def test_lambda_zero_is_the_run_without_the_option_bit_for_bit(runs: dict[str, Trainer]) -> None:
    plain, zero = runs["plain"], runs["zero"]
    assert_same_models(plain.models, zero.models)  # weights, optimiser states, entropy coefficient
    _same_buffers(plain, zero)  # every observation, action and reward
    assert _progress(plain.out) == _progress(zero.out)
    for a in (PED, VEH):  # the code path is SB3's own: its buffer, no hook on the actor's optimiser
        assert type(zero.models[a].replay_buffer) is ReplayBuffer
        assert not zero.models[a].actor.optimizer._optimizer_step_pre_hooks
    assert zero.hr is None  # the BC folder is not even loaded
    saved = json.loads((zero.out / "config.json").read_text())["settings"]
    assert saved["hr_lambda"] == 0.0 and saved["hr_bc"] == str(BC)


def _held_states(tr: Trainer, n: int = 64) -> BatchSim:
    """``n`` fresh start states of the run's site from a stream no training episode draws from."""
    sim = BatchSim(n, tr.variant, tr.site.sim_cfg, tr.scene)
    rng = np.random.default_rng(123)
    for i in range(n):
        sim.reset_one(i, tr._draw(np.random.default_rng(int(rng.integers(2**63)))))
    return sim


def _gap_to_bc(tr: Trainer, sim: BatchSim) -> dict[str, float]:
    """Mean |policy's mean action - BC's action on the true state| in SB3's [-1, 1] units, on
    the actions BC gives."""
    bc = BCTargets(str(BC), tr.site.sim_cfg, tr.spaces).targets(sim)
    obs = dict(zip((PED, VEH), sim.observe(), strict=True))
    gap = {}
    for a in (PED, VEH):
        with torch.no_grad():
            o = torch.as_tensor(obs[a], dtype=torch.float32)
            mean, _, _ = tr.models[a].actor.get_action_dist_params(o)
        k = BC_DIMS[a]
        gap[a] = float(np.abs(np.tanh(mean[:, :k].numpy()) - np.tanh(bc[a])).mean())
    return gap


def test_a_large_lambda_moves_both_agents_mean_actions_towards_bc_on_held_states(
        runs: dict[str, Trainer]) -> None:
    sim = _held_states(runs["plain"])
    plain, large = _gap_to_bc(runs["plain"], sim), _gap_to_bc(runs["large"], sim)
    start = start_run(tiny_config(**LONG), runs["plain"].out.parent / "untrained")  # seed 3's initial actors
    before = _gap_to_bc(start, sim)
    assert runs["large"].cfg.learner_processes == 2  # the vehicle's learner was a child process
    for a in (PED, VEH):
        assert large[a] < 0.75 * plain[a], (a, before[a], plain[a], large[a])
        assert large[a] < 0.75 * before[a], (a, before[a], plain[a], large[a])


def _rollout(tr: Trainer, n: int = 16, steps: int = 60) -> list[dict[str, Any]]:
    """The saved run's deterministic policy from fresh start states: per step the live masks,
    the commands, and the gait and vehicle state before and after."""
    pol = load_run(tr.out, variant="VMC")
    sim = _held_states(tr, n)
    w_veh = sim.episode_value("w_veh").copy()
    rows = []
    for _ in range(steps):
        live = ~sim.ended
        g = sim.gait
        row: dict[str, Any] = {"ped": live & ~sim.ped.done, "veh": live & ~sim.veh.done, "w_veh": w_veh,
                               "in_step": g.in_step.copy(), "target": g.step_target.copy(),
                               "speed": g.speed.copy(), "accel": g.step_accel.copy(),
                               "left": g.step_time_left.copy(), "veh_accel": sim.veh.accel.copy()}
        a_ped, a_veh = pol.act(*sim.observe(), deterministic=True)
        b = sim.action_bounds
        row["cmd_speed"] = np.clip(a_ped[:, 0], b.ped_low[0], b.ped_high[0])
        row["cmd_accel"] = np.clip(a_veh[:, 0], b.veh_low[0], b.veh_high[0])
        sim.step(a_ped, a_veh)
        row.update(target_after=g.step_target.copy(), speed_after=g.speed.copy(),
                   veh_accel_after=sim.veh.accel.copy())
        rows.append(row)
    return rows


def test_the_regularised_vmc_keeps_ballistic_steps_and_the_drivers_low_pass(runs: dict[str, Trainer]) -> None:
    tr = runs["large"]
    rows = _rollout(tr)
    dt = tr.site.sim_cfg.dt
    mid_asks, onsets, lagged = 0, 0, []
    for r in rows:
        mid = r["ped"] & r["in_step"]
        # Mid-step the command is ignored: the step's target holds and the speed follows the
        # step's constant acceleration (or ends at its target).
        np.testing.assert_array_equal(r["target_after"][mid], r["target"][mid])
        expected = np.where(r["left"] > dt, r["speed"] + r["accel"] * dt, r["target"])
        np.testing.assert_allclose(r["speed_after"][mid], expected[mid], atol=1e-6)
        mid_asks += int(np.sum(np.abs(r["cmd_speed"] - r["target"])[mid] > 0.05))
        onset = r["ped"] & ~r["in_step"]  # a new step takes the command
        np.testing.assert_allclose(r["target_after"][onset], r["cmd_speed"][onset], atol=1e-9)
        onsets += int(onset.sum())
        v = r["veh"]  # a_t = a_{t-1} + (a_target - a_{t-1}) / w_veh
        lowpassed = r["veh_accel"] + (r["cmd_accel"] - r["veh_accel"]) / r["w_veh"]
        np.testing.assert_allclose(r["veh_accel_after"][v], lowpassed[v], atol=1e-9)
        lagged.extend(np.abs(r["cmd_accel"] - r["veh_accel_after"])[v])
    # Not vacuous: the regularised policy asked for other speeds mid-step, steps did start,
    # and the acceleration lagged the driver's commands.
    assert mid_asks > 20 and onsets > 20
    assert np.mean(lagged) > 0.1  # m/s^2


def test_regularised_runs_are_the_same_in_one_or_two_processes_and_after_a_resume(tmp_path: Path) -> None:
    hr = dict(variant="VMC", hr_lambda=1.0, hr_bc=str(BC), seed=5)
    two = start_run(tiny_config(steps=400, learner_processes=2, **hr), tmp_path / "two")
    two.run()
    one = start_run(tiny_config(steps=400, learner_processes=1, **hr), tmp_path / "one")
    one.run()
    half = start_run(tiny_config(steps=240, **hr), tmp_path / "half")
    half.run()
    resumed = resume_run(tmp_path / "half", {"steps": 400})
    resumed.run()
    for other in (one, resumed):
        assert_same_models(two.models, other.models)
        _same_buffers(two, other, (*BUFFER_ARRAYS, "bc_mean"))  # BC's targets stored alike
    for a in (PED, VEH):  # the hook is back on every loaded optimiser
        assert len(resumed.models[a].actor.optimizer._optimizer_step_pre_hooks) == 1
    saved = json.loads((tmp_path / "half" / "config.json").read_text())["settings"]
    assert saved["hr_lambda"] == 1.0 and saved["hr_bc"] == str(BC)
    plain = start_run(tiny_config(steps=400, variant="VMC", seed=5), tmp_path / "plain")
    plain.run()
    with pytest.raises(AssertionError):  # the term acted: without it the same seed learns otherwise
        assert_same_models(two.models, plain.models)


def test_a_run_saved_without_the_settings_loads_and_resumes(tiny_runs: Any, tmp_path: Path) -> None:
    run = tmp_path / "old"
    shutil.copytree(tiny_runs(variant="NC", steps=240), run)
    cfg_path = run / "config.json"
    d = json.loads(cfg_path.read_text())
    for k in ("hr_lambda", "hr_bc", "hr_bc_sd"):
        del d["settings"][k]
    cfg_path.write_text(json.dumps(d))
    assert load_run(run, variant="NC").models[PED].replay_buffer is not None
    tr = resume_run(run, {"steps": 320})
    assert tr.cfg.hr_lambda == 0.0 and tr.hr is None
    assert type(tr.models[PED].replay_buffer) is ReplayBuffer
    tr.run()
    assert tr.env_steps == 320
