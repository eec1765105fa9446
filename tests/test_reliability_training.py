"""Training runs under kills, signals, damaged checkpoints and bad arguments (issue 12).

The promise (docs/reliability.md): a run stopped by SIGTERM / Ctrl-C at any moment and
resumed ends bit-identical to the uninterrupted run; a run killed with SIGKILL loses at
most the wall-clock checkpoint interval and can always be continued with ``--resume``.
The kills are real signals to real ``python -m training.sac`` processes.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import tiny_config, tiny_settings

from pedmujoco.envs.env import PED, VEH
from training.runfolder.checkpoint import STATE_FILE
from training.runfolder.run_dir import RunError
from training.sac.launch import resume_run, start_run
from training.sac.run import main
from training.settings.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
TINY = tiny_settings(eval_every=400, log_every=200, checkpoint_minutes=0.0)


def tiny(**kw) -> TrainConfig:  # type: ignore[no-untyped-def]
    return tiny_config(TINY, **kw)


def cli_args(cfg: TrainConfig) -> list[str]:
    args = []
    for k in TINY:
        v = getattr(cfg, k)
        args += [f"--{k.replace('_', '-')}", *(map(str, v) if isinstance(v, tuple) else [str(v)])]
    return [*args, "--steps", str(cfg.steps), "--seed", str(cfg.seed), "--no-progress"]


def launch(args: list[str]) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "training.sac", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def model_tensors(models: dict) -> dict[str, torch.Tensor]:  # type: ignore[type-arg]
    """Every tensor of both models: weights, targets, entropy coefficient and optimiser states."""
    out: dict[str, torch.Tensor] = {}
    for a in (PED, VEH):
        m = models[a]
        for k, v in m.policy.state_dict().items():
            out[f"{a}.policy.{k}"] = v
        out[f"{a}.log_ent_coef"] = m.log_ent_coef.detach()
        for name, opt in (("actor", m.actor.optimizer), ("critic", m.critic.optimizer),
                          ("ent_coef", m.ent_coef_optimizer)):
            for pid, st in opt.state_dict()["state"].items():
                for k, v in st.items():
                    out[f"{a}.{name}_optimizer.{pid}.{k}"] = torch.as_tensor(v)
        out[f"{a}.n_updates"] = torch.tensor(m._n_updates)
    return out


def assert_same_models(a: dict, b: dict) -> None:  # type: ignore[type-arg]
    ta, tb = model_tensors(a), model_tensors(b)
    assert ta.keys() == tb.keys()
    differ = [k for k in ta if not torch.equal(ta[k], tb[k])]
    assert not differ, f"{len(differ)} of {len(ta)} tensors differ, e.g. {differ[:3]}"


def wait_for(path: Path, proc: subprocess.Popen[str], timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None or path.exists(), proc.communicate()[1][-2000:]
        assert time.monotonic() - t0 < timeout_s, f"{path} never appeared"
        time.sleep(0.05)


MOMENTS = ("inside the simulator step", "between the two models' train()", "after both train()",
           "inside an episode reset", "inside a checkpoint write")


def arm(monkeypatch, tr, moment: str, after: int) -> None:  # type: ignore[no-untyped-def]
    """SIGTERM to this process at the ``after``-th call of the place named ``moment``.

    Patched on the classes (never on the models, whose attributes a checkpoint saves)."""
    from stable_baselines3 import SAC

    from pedmujoco.sim.batch import BatchSim
    from training.sac.trainer import Trainer

    cls, name, target = {
        MOMENTS[0]: (BatchSim, "step", tr.sim),
        MOMENTS[1]: (SAC, "train", tr.models[PED]),
        MOMENTS[2]: (SAC, "train", tr.models[VEH]),
        MOMENTS[3]: (Trainer, "_reset_slot", tr),
        MOMENTS[4]: (SAC, "save_replay_buffer", tr.models[PED]),
    }[moment]
    real = getattr(cls, name)
    calls = {"n": 0}

    def wrapped(self, *a, **k):  # type: ignore[no-untyped-def]
        out = real(self, *a, **k)
        if self is target:
            calls["n"] += 1
            if calls["n"] == after:
                signal.raise_signal(signal.SIGTERM)  # the handler runs right here, mid-iteration
        return out

    monkeypatch.setattr(cls, name, wrapped)


def raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def test_sigterm_at_random_moments_then_resume_is_bit_identical(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """SIGTERMs inside the step, between and after the two models' training, in an episode
    reset and in a checkpoint write, a resume after each; the end equals the uninterrupted
    run tensor by tensor (the optimisers' states and the replay buffers included)."""
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    # One process: the moments inside a model's train() are patched in this process
    # (tests/test_learners.py interrupts a run with the vehicle's learner in its own process).
    cfg = tiny(steps=960, seed=3, checkpoint_every=240, learner_processes=1)
    full = start_run(cfg, tmp_path / "full")
    full.run()
    rng = np.random.default_rng(12)
    order = [MOMENTS[i] for i in rng.permutation(len(MOMENTS))]
    tr = start_run(cfg, tmp_path / "run")
    stopped_at = []
    # Outside run() the handler training.sac.run used to install (raise KeyboardInterrupt where the
    # signal lands): run() must replace it by its deferring one, and restore it afterwards.
    prev = signal.signal(signal.SIGTERM, raise_keyboard_interrupt)
    try:
        for moment in order:
            with monkeypatch.context() as m:
                rare = "checkpoint" in moment or "reset" in moment
                arm(m, tr, moment, after=int(rng.integers(1, 3 if rare else 30)))
                reason = tr.run()
            if reason != "interrupted":  # the place was not reached before the end
                break
            stopped_at.append(tr.env_steps)
            tr = resume_run(tmp_path / "run")
            assert tr.env_steps == stopped_at[-1]
            assert tr.models[PED]._n_updates == tr.models[VEH]._n_updates  # never a torn state
        else:
            assert tr.run() == f"reached {cfg.steps} steps"
    finally:
        signal.signal(signal.SIGTERM, prev)
    assert len(set(stopped_at)) >= 4, stopped_at  # the moments did vary
    assert tr.env_steps == full.env_steps == cfg.steps
    assert_same_models(full.models, tr.models)
    for a in (PED, VEH):
        ba, bb = full.models[a].replay_buffer, tr.models[a].replay_buffer
        assert ba.pos == bb.pos and np.array_equal(ba.observations, bb.observations)
        assert np.array_equal(ba.actions, bb.actions) and np.array_equal(ba.rewards, bb.rewards)


def test_sigterm_then_sigkill_of_a_real_process(tmp_path: Path) -> None:
    """A real ``python -m training.sac``: SIGTERM -> exit 130 with a checkpoint; resumed, then
    ``kill -9``: the newest checkpoint is younger than the wall-clock interval (plus one
    write); ``--resume`` continues to the end (bit-identity: the in-process test above)."""
    interval_min = 0.02  # 1.2 s
    cfg = tiny(steps=100_000, seed=4, checkpoint_minutes=interval_min)  # never ends before a kill
    run = tmp_path / "run"
    ck = run / "checkpoint" / STATE_FILE
    proc = launch(cli_args(cfg) + ["--out", str(run)])
    wait_for(ck, proc)
    proc.terminate()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err[-2000:]
    assert "continue with: python -m training.sac --resume" in err
    first = ck.stat().st_mtime
    proc = launch(["--resume", str(run), "--no-progress"])
    t0 = time.monotonic()
    while ck.stat().st_mtime == first:  # the resumed run's first wall-clock checkpoint
        assert proc.poll() is None and time.monotonic() - t0 < 120
        time.sleep(0.05)
    time.sleep(1.5)
    assert proc.poll() is None, "the run ended before the kill"
    proc.kill()
    killed_at = time.time()
    proc.communicate(timeout=60)
    age = killed_at - ck.stat().st_mtime
    write_s = 2.0  # generous bound on one checkpoint write of this tiny run on a loaded machine
    assert age <= 60 * interval_min + write_s, f"last checkpoint {age:.1f} s before the kill"
    with open(ck, "rb") as f:
        at = pickle.load(f)["env_steps"]  # noqa: S301
    assert 0 < at < cfg.steps
    end = at + 160  # a shorter --steps (a resumable setting) keeps the test short
    assert main(["--resume", str(run), "--no-progress", "--steps", str(end)]) == 0
    with open(ck, "rb") as f:
        assert pickle.load(f)["env_steps"] == end  # noqa: S301


def test_wall_clock_schedule_fires_after_its_interval() -> None:
    from training.sac.schedules import EveryMinutes

    now = {"t": 0.0}
    fired: list[float] = []
    s = EveryMinutes("checkpoint_wall", 0.5, lambda: fired.append(now["t"]), clock=lambda: now["t"])
    for t in (10.0, 29.9, 30.0, 45.0, 59.9, 60.5, 200.0):
        now["t"] = t
        assert s(0) is None  # never a stop reason
    assert fired == [30.0, 60.5, 200.0]
    never = EveryMinutes("off", 0.0, lambda: fired.append(-1.0), clock=lambda: 1e9)
    never(0)
    assert fired[-1] != -1.0


def test_resume_of_a_run_killed_before_its_first_checkpoint_restarts(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    cfg = tiny(steps=320, seed=5)
    start_run(cfg, tmp_path / "run")  # config.json written, then "killed": no checkpoint
    tr = resume_run(tmp_path / "run")
    assert "restarting the run from step 0" in capsys.readouterr().err
    assert tr.env_steps == 0
    tr.run()
    full = start_run(cfg, tmp_path / "full")
    full.run()
    assert_same_models(full.models, tr.models)


def test_stale_checkpoint_temp_folders_are_removed_on_resume(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    tr = start_run(tiny(steps=160), tmp_path / "run")
    tr.run()
    stale = tmp_path / "run" / ".checkpoint.k3j2_x"
    stale.mkdir()
    (stale / "pedestrian_buffer.pkl").write_bytes(b"\0" * 1000)
    resume_run(tmp_path / "run", {"steps": 320})
    assert not stale.exists()
    assert "removed" in capsys.readouterr().err and (tmp_path / "run" / "checkpoint").is_dir()


@pytest.fixture(scope="module")
def two_checkpoints(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run with checkpoints at 160 steps (checkpoint.old) and 240 steps (checkpoint)."""
    out = tmp_path_factory.mktemp("ck") / "run"
    tr = start_run(tiny(steps=240, checkpoint_every=160), out)
    tr.run()
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("damage", ["truncated", "empty", "random", "buffer_truncated"])
def test_corrupt_checkpoint_names_the_file_and_falls_back_to_old(
        two_checkpoints: Path, tmp_path: Path, capsys, damage: str) -> None:  # type: ignore[no-untyped-def]
    run = _copy(two_checkpoints, tmp_path / "run")
    target = run / "checkpoint" / ("pedestrian_buffer.pkl" if damage == "buffer_truncated" else STATE_FILE)
    data = target.read_bytes()
    target.write_bytes({"truncated": data[: len(data) // 2], "empty": b"",
                        "random": np.random.default_rng(0).bytes(4096),
                        "buffer_truncated": data[: len(data) // 3]}[damage])
    tr = resume_run(run)
    err = capsys.readouterr().err
    assert f"error: {target}: unreadable" in err and "checkpoint.old" in err
    assert tr.env_steps == 160  # the checkpoint before


def test_both_checkpoints_corrupt_is_an_error_line(two_checkpoints: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    run = _copy(two_checkpoints, tmp_path / "run")
    for name in ("checkpoint", "checkpoint.old"):
        (run / name / STATE_FILE).write_bytes(b"\x80\x05garbage")
    assert main(["--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err
    assert str(run / "checkpoint.old" / STATE_FILE) in err and "restart the run from step 0" in err


def test_negative_seed_names_seed_and_leaves_no_folder(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--seed", "-1", "--out", str(tmp_path / "run"), "--steps", "96"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_resume_refuses_a_changed_meta_json(tmp_path: Path) -> None:
    from pedmujoco.world.geometry import SiteGeometry
    from tests.test_training import _write_data_set

    path = tmp_path / "set.csv"
    _write_data_set(path, SiteGeometry())
    start_run(tiny(steps=96, data=str(path)), tmp_path / "run").run()
    meta = tmp_path / "set.meta.json"
    d = json.loads(meta.read_text())
    d["site"]["lane_width"] = 3.0  # from 3.5 m: still a valid site
    meta.write_text(json.dumps(d))
    with pytest.raises(RunError, match="meta.json changed"):
        resume_run(tmp_path / "run", {"steps": 192})


def test_unwritable_out_is_refused_before_any_work(tmp_path: Path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pedmujoco.tools.destinations as dest

    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(dest.os, "access", lambda p, m: False if Path(p) == ro else real(p, m))
    assert main(["--out", str(ro / "run"), "--steps", "96"]) == 2
    assert "not writable" in capsys.readouterr().err
    assert list(ro.iterdir()) == []


def test_training_stderr_has_no_legend_warnings(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A run stopped before its first progress row draws an empty curve: no matplotlib warning."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["--out", str(tmp_path / "run"), "--steps", "8", "--n-envs", "8",
                     "--eval-episodes", "4", "--net-arch", "8", "--no-progress"]) == 0
    assert "legend" not in capsys.readouterr().err
