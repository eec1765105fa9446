"""Learners in their own process (training.sac.learners, issue 16): the same run bit for bit as
one process, SIGTERMs while the child trains resume to it, a dead child is an error that
says so, a killed trainer leaves no orphan, and runs saved before keep how they trained."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pedmujoco.envs.env import PED, VEH
from tests.test_reliability_training import assert_same_models, cli_args, launch, tiny, wait_for
from training.runfolder.run_dir import RunError
from training.sac.launch import resume_run, start_run
from training.sac.learner_process import ProcessLearner
from training.sac.learner_rng import global_rng, learner_stream
from training.settings.config import BEFORE_ISSUE_16, LEGACY, TrainConfig


def _same_buffers(a, b) -> None:  # type: ignore[no-untyped-def]
    for agent in (PED, VEH):
        ba, bb = a.models[agent].replay_buffer, b.models[agent].replay_buffer
        assert ba.pos == bb.pos and ba.full == bb.full
        for name in ("observations", "next_observations", "actions", "rewards", "dones"):
            assert np.array_equal(getattr(ba, name), getattr(bb, name)), name


def test_two_processes_give_the_one_process_run_bit_for_bit(tmp_path: Path) -> None:
    one = start_run(tiny(steps=640, seed=5, learner_processes=1), tmp_path / "one")
    one.run()
    two = start_run(tiny(steps=640, seed=5, learner_processes=2), tmp_path / "two")
    assert two.run() == "reached 640 steps"
    assert two.grad_steps() > 50 and not any(lr.remote for lr in two.learners.values())
    assert_same_models(one.models, two.models)  # the child's whole state came back
    _same_buffers(one, two)
    clock = ("wall_s", "cpu_s")
    assert [{k: v for k, v in r.items() if k not in clock} for r in one.eval_rows] == \
        [{k: v for k, v in r.items() if k not in clock} for r in two.eval_rows]
    # What the two runs wrote is the same model too.
    for agent in (PED, VEH):
        from stable_baselines3 import SAC

        m1, m2 = SAC.load(tmp_path / "one" / f"{agent}.zip"), SAC.load(tmp_path / "two" / f"{agent}.zip")
        assert all(torch.equal(v, m2.policy.state_dict()[k]) for k, v in m1.policy.state_dict().items())


def test_own_streams_leave_the_acting_stream_alone() -> None:
    """A learner's stream is drawn without moving the process's global generators."""
    before = global_rng()
    s0, s1 = learner_stream(3, 0), learner_stream(3, 1)
    after = global_rng()
    assert torch.equal(before[0], after[0]) and np.array_equal(before[1][1], after[1][1])
    assert not torch.equal(s0[0], s1[0])  # the two agents' streams differ
    assert torch.equal(learner_stream(3, 0)[0], s0[0])  # and are the seed's


def test_sigterm_while_the_child_trains_then_resume_is_the_one_process_run(tmp_path: Path,  # type: ignore[no-untyped-def]
                                                                            monkeypatch) -> None:
    """SIGTERM right after the vehicle's child was handed a training call, and inside a
    simulator step; each time a resume; the end equals the uninterrupted one-process run."""
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    from pedmujoco.sim.batch import BatchSim

    cfg = tiny(steps=800, seed=6, checkpoint_every=240, learner_processes=2)
    full = start_run(TrainConfig(**{**cfg.to_dict(), "net_arch": cfg.net_arch, "learner_processes": 1}),
                     tmp_path / "full")
    full.run()
    tr = start_run(cfg, tmp_path / "run")
    stops = []
    for cls, name, after in ((ProcessLearner, "start_train", 9), (BatchSim, "step", 47),
                             (ProcessLearner, "start_train", 21)):
        real = getattr(cls, name)
        calls = {"n": 0}

        def wrapped(self, *a, _real=real, _calls=calls, _after=after, **k):  # type: ignore[no-untyped-def]
            out = _real(self, *a, **k)
            _calls["n"] += 1
            if _calls["n"] == _after:
                signal.raise_signal(signal.SIGTERM)
            return out

        with monkeypatch.context() as m:
            m.setattr(cls, name, wrapped)
            assert tr.run() == "interrupted"
        stops.append(tr.env_steps)
        tr = resume_run(tmp_path / "run")
        assert tr.models[PED]._n_updates == tr.models[VEH]._n_updates
    assert tr.run() == f"reached {cfg.steps} steps"
    assert len(set(stops)) == 3, stops
    assert_same_models(full.models, tr.models)
    _same_buffers(full, tr)


def test_a_dead_child_is_an_error_naming_it(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    tr = start_run(tiny(steps=2_000, seed=1, learner_processes=2), tmp_path / "run")
    real = ProcessLearner.finish_train
    state = {"n": 0}

    def kill_child_then_finish(self) -> None:  # type: ignore[no-untyped-def]
        state["n"] += 1
        if state["n"] == 5:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.join(5)
        real(self)

    monkeypatch.setattr(ProcessLearner, "finish_train", kill_child_then_finish)
    with pytest.raises(RunError, match=r"vehicle's learner process \(pid \d+\) ended unexpectedly"):
        tr.run()
    # Nothing was checkpointed from the torn state: the run (no checkpoint yet) restarts at 0.
    assert resume_run(tmp_path / "run").env_steps == 0


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_a_killed_trainer_leaves_no_learner_process(tmp_path: Path) -> None:
    """``kill -9`` of a real ``python -m training.sac`` with two learner processes: the
    vehicle's learner notices its trainer is gone and ends (no orphan holding a core)."""
    cfg = tiny(steps=100_000, seed=2, checkpoint_minutes=0.02, learner_processes=2)
    run = tmp_path / "run"
    proc = launch([*cli_args(cfg), "--learner-processes", "2", "--out", str(run)])
    try:
        wait_for(run / "checkpoint" / "state.pkl", proc)
        learners = []
        for _ in range(100):  # the forkserver's child: a grandchild of the trainer
            learners = [g for c in _children(proc.pid) for g in _children(c)]
            if learners:
                break
            time.sleep(0.1)
        assert learners, "no learner process found under the trainer"
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 20
        while any(_alive(p) for p in learners) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in learners), learners
    finally:
        if proc.poll() is None:
            proc.kill()


def test_runs_saved_before_the_settings_keep_how_they_trained() -> None:
    d = TrainConfig().to_dict()
    for k in LEGACY:
        d.pop(k)
    old = TrainConfig.from_dict(d)
    assert {k: getattr(old, k) for k in LEGACY} == LEGACY == {
        "learner_processes": 1, "learner_rng": "shared", "adam": "loop",
        "time_preference": "discounted",  # issue 27: runs before it maximised the discounted return
        "warmup": "box"}  # runs before 2026-12-24 drew their warm-up over the whole Box
    with pytest.raises(ValueError, match="learner_rng 'own'"):
        TrainConfig(learner_processes=2, learner_rng="shared")
    with pytest.raises(ValueError, match="--adam"):
        TrainConfig(adam="sgd")


def test_the_compare_baseline_is_how_runs_trained_before_issue_16() -> None:
    """bench/train_speed.py compare measures against BEFORE_ISSUE_16: a config.json written
    then (the schedule saved, the learner settings not yet there) loads as exactly that, and
    every setting in it is one that issue 16 changed (so the baseline is not today's run)."""
    d = TrainConfig(batch_size=256, gradient_steps=4, tau=0.005).to_dict()
    for k in LEGACY:
        d.pop(k)
    assert TrainConfig.from_dict(d) == TrainConfig(**BEFORE_ISSUE_16)
    today = TrainConfig()
    assert {k for k, v in BEFORE_ISSUE_16.items() if getattr(today, k) != v} == set(BEFORE_ISSUE_16)


def test_a_legacy_run_resumes_bit_identically(tmp_path: Path) -> None:
    """The settings of runs made before (shared streams, SB3's default Adam, one process)."""
    n = 320
    cfg = tiny(steps=2 * n, seed=4, **LEGACY)
    full = start_run(cfg, tmp_path / "full")
    full.run()
    half = start_run(tiny(steps=n, seed=4, **LEGACY), tmp_path / "half")
    half.run()
    resumed = resume_run(tmp_path / "half", {"steps": 2 * n})
    resumed.run()
    assert_same_models(full.models, resumed.models)
    saved = json.loads((tmp_path / "half" / "config.json").read_text())["settings"]
    assert {k: saved[k] for k in LEGACY} == LEGACY


def test_the_fused_adam_reaches_the_models(tmp_path: Path) -> None:
    tr = start_run(tiny(steps=96, adam="fused"), tmp_path / "run")
    for agent in (PED, VEH):
        m = tr.models[agent]
        assert m.actor.optimizer.defaults["fused"] and m.critic.optimizer.defaults["fused"]
    loop = start_run(tiny(steps=96, adam="loop"), tmp_path / "loop")
    assert not loop.models[PED].actor.optimizer.defaults.get("fused")


def test_switching_learner_processes_on_resume_changes_nothing(tmp_path: Path) -> None:
    n = 320
    full = start_run(tiny(steps=2 * n, seed=8, learner_processes=1), tmp_path / "full")
    full.run()
    half = start_run(tiny(steps=n, seed=8, learner_processes=2), tmp_path / "half")
    half.run()
    resumed = resume_run(tmp_path / "half", {"steps": 2 * n, "learner_processes": 1})
    resumed.run()
    assert_same_models(full.models, resumed.models)
