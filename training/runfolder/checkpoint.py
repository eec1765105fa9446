"""The trainer's checkpoint: models, replay buffers and the exact loop state, swapped in atomically.

Why explicit: ``--resume`` must continue as if the run had not stopped, so every
generator state, every counter and every running episode is saved. The simulator's
part is ``BatchSim.state_dict()`` (named arrays), not its pickled attributes, so a
rename inside the simulator cannot silently corrupt a checkpoint. Checkpoints of run
format version 1 pickled the simulator's ``__dict__``; they are refused with that said
(the run's final policies still load with ``training.loader.load_run``).
"""

from __future__ import annotations

import os
import pickle
import shutil
import sys
import tempfile
from collections import deque
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import SAC

from training.runfolder.agents import AgentSpaces, resolve_device
from training.runfolder.hr_loss import regularise
from training.runfolder.run_dir import AGENTS, CHECKPOINT, RunError


class CheckpointUnreadable(RunError):
    """A checkpoint file is missing, truncated or not ours; the message names the file."""


class NoWholeCheckpoint(RunError):
    """A run folder holds checkpoints, but not one whose every file reads (a study starts
    such a run again from step 0: what it would resume is gone)."""


class Trainer(Protocol):
    """What a checkpoint saves and restores of ``training.sac.trainer.Trainer`` (the loop state)."""

    out: Path
    cfg: Any  # TrainConfig (its device)
    spaces: Any
    models: dict[str, SAC]
    learners: dict[str, Any]  # training.sac.learners: where each model trains, and its stream
    learner_rng: dict[str, Any]
    sim: Any  # BatchSim
    env_steps: int
    episodes: int
    wall_s: float
    cpu_s: float
    master: np.random.Generator
    warmup_rng: np.random.Generator
    ret: dict[str, np.ndarray]
    goal_step: dict[str, np.ndarray]
    recent: deque[dict[str, float]]
    window: list[dict[str, float]]
    progress_rows: list[dict[str, Any]]
    eval_rows: list[dict[str, Any]]
    every: list[Any]  # schedules with .name and .next_at
    timers: Any

    def wall_now(self) -> float: ...

    def cpu_now(self) -> float: ...

CHECKPOINT_VERSION = 2
"""Layout of state.pkl; 2 = the run format version that introduced BatchSim.state_dict()."""
STATE_FILE = "state.pkl"
TEMP_PREFIX = f".{CHECKPOINT}."  # a checkpoint being written; stale ones are removed on resume
RECENT = 100  # episodes in the live success/collision rates of the progress bar


def trainer_state(tr: Trainer) -> dict[str, Any]:
    return {
        "checkpoint_version": CHECKPOINT_VERSION,
        "env_steps": tr.env_steps, "episodes": tr.episodes, "wall_s": tr.wall_now(),
        "cpu_s": tr.cpu_now(),
        "master": tr.master.bit_generator.state, "warmup": tr.warmup_rng.bit_generator.state,
        "sim": tr.sim.state_dict(), "ret": tr.ret, "goal_step": tr.goal_step,
        "recent": list(tr.recent), "window": tr.window,
        "progress_rows": tr.progress_rows, "eval_rows": tr.eval_rows,
        "schedules": {s.name: s.next_at for s in tr.every},
        "torch_rng": torch.get_rng_state(), "np_global_rng": np.random.get_state(),  # noqa: NPY002 (SB3 state)
        "learner_rng": {a: tr.learners[a].rng_state() for a in AGENTS},  # None: the global ones
        "timers": tr.timers.t,
    }


def save_checkpoint(tr: Trainer) -> None:
    """Write everything to a fresh folder, then swap it in: never half a checkpoint.

    The previous checkpoint is kept as ``checkpoint.old`` (twice the disk, 45-100 MB per
    checkpoint at the defaults): if the newest one is ever found unreadable, resuming falls
    back to it instead of losing the run."""
    tmp = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}", dir=tr.out))
    try:
        for a in AGENTS:  # a learner in a process of its own writes its files itself
            tr.learners[a].save(tmp / f"{a}.zip", tmp / f"{a}_buffer.pkl")
        with open(tmp / STATE_FILE, "wb") as f:
            pickle.dump(trainer_state(tr), f, protocol=pickle.HIGHEST_PROTOCOL)
            f.flush()
            os.fsync(f.fileno())
        final, old = tr.out / CHECKPOINT, tr.out / f"{CHECKPOINT}.old"
        if final.exists():
            if old.exists():
                shutil.rmtree(old)
            os.replace(final, old)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def remove_stale_temps(out: Path) -> list[Path]:
    """Remove the ``.checkpoint.*`` folders a kill during a checkpoint write left behind
    (each as large as a checkpoint); returns what was removed. Call it only while no
    other process trains in ``out`` (resuming: the run is not running)."""
    stale = sorted(p for p in Path(out).glob(f"{TEMP_PREFIX}*") if p.is_dir())
    for p in stale:
        shutil.rmtree(p, ignore_errors=True)
    return stale


def has_checkpoint(out: Path) -> bool:
    """Whether ``out`` holds a checkpoint (whole or not) to resume from."""
    return any((Path(out) / name / STATE_FILE).exists() for name in (CHECKPOINT, f"{CHECKPOINT}.old"))


def _read_state(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            st = pickle.load(f)  # noqa: S301 - our own checkpoint
    except Exception as e:  # noqa: BLE001 - truncated, empty or random bytes: any unpickling error
        raise CheckpointUnreadable(f"{path}: unreadable ({type(e).__name__}: {e or 'empty'})") from e
    if not isinstance(st, dict) or "env_steps" not in st:
        raise CheckpointUnreadable(f"{path}: not a training checkpoint state")
    return st


def _read_models(tr: Trainer, ck: Path) -> dict[str, SAC]:
    models: dict[str, SAC] = {}
    for a in AGENTS:
        for name in (f"{a}.zip", f"{a}_buffer.pkl"):
            if not (ck / name).is_file():
                raise CheckpointUnreadable(f"{ck / name}: missing")
        try:
            m = SAC.load(ck / f"{a}.zip", env=AgentSpaces(*tr.spaces[a]),
                         device=resolve_device(tr.cfg.device))
        except Exception as e:  # noqa: BLE001 - a damaged zip fails in many ways
            raise CheckpointUnreadable(f"{ck / f'{a}.zip'}: unreadable ({type(e).__name__}: {e})") from e
        try:
            m.load_replay_buffer(ck / f"{a}_buffer.pkl")
        except Exception as e:  # noqa: BLE001 - truncated pickle: EOFError, UnpicklingError, ...
            raise CheckpointUnreadable(
                f"{ck / f'{a}_buffer.pkl'}: unreadable ({type(e).__name__}: {e or 'empty'})") from e
        regularise(m)  # the human regulariser's hook, if the run has one (training.runfolder.hr_loss)
        models[a] = m
    return models


def load_checkpoint(tr: Trainer) -> None:
    """Restore models, buffers and the loop state of ``tr.out``'s last whole checkpoint into ``tr``.

    ``checkpoint/`` first; when a file of it is unreadable, an ``error:`` line names the
    file and ``checkpoint.old/`` (the one before) is tried. ``tr`` is changed only once a
    checkpoint has been read whole."""
    problems: list[str] = []
    for name in (CHECKPOINT, f"{CHECKPOINT}.old"):
        ck = tr.out / name
        if not (ck / STATE_FILE).exists():
            continue
        try:
            st = _read_state(ck / STATE_FILE)
            version = st.get("checkpoint_version", 1)
            if version != CHECKPOINT_VERSION:
                raise RunError(f"--resume {tr.out}: checkpoint of run format version {version} (it "
                               "pickled the simulator's attributes); this code resumes version "
                               f"{CHECKPOINT_VERSION} only. Its final policies still load "
                               "(training.loader.load_run); train a new run to continue")
            models = _read_models(tr, ck)
        except CheckpointUnreadable as e:
            problems.append(str(e))
            more = "; trying checkpoint.old" if name == CHECKPOINT else ""
            print(f"error: {e}{more}", file=sys.stderr)
            continue
        if problems:
            print(f"note: resuming from {ck} (the checkpoint before the unreadable one)", file=sys.stderr)
        _restore(tr, models, st)
        return
    if problems:
        raise NoWholeCheckpoint(f"--resume {tr.out}: no whole checkpoint ({'; '.join(problems)}). Delete "
                       f"{tr.out / CHECKPOINT} and {tr.out / CHECKPOINT}.old to restart the run from step 0")
    raise RunError(f"--resume {tr.out}: no checkpoint in it (checkpoint/{STATE_FILE})")


def _restore(tr: Trainer, models: dict[str, SAC], st: dict[str, Any]) -> None:
    tr.models = models
    tr.env_steps, tr.episodes, tr.wall_s = st["env_steps"], st["episodes"], st["wall_s"]
    tr.cpu_s = st["cpu_s"]
    tr.master.bit_generator.state = st["master"]
    tr.warmup_rng.bit_generator.state = st["warmup"]
    tr.sim.load_state_dict(st["sim"])
    tr.ret, tr.goal_step = st["ret"], st["goal_step"]
    tr.recent = deque(st["recent"], maxlen=RECENT)
    tr.window = st["window"]
    tr.progress_rows, tr.eval_rows = st["progress_rows"], st["eval_rows"]
    for s in tr.every:
        s.next_at = st["schedules"][s.name]
    torch.set_rng_state(st["torch_rng"])
    np.random.set_state(st["np_global_rng"])  # noqa: NPY002 - SB3 samples its buffer from it
    tr.learner_rng = dict(st.get("learner_rng") or dict.fromkeys(AGENTS))  # older: shared streams
    if (tr.cfg.learner_rng == "own") != all(v is not None for v in tr.learner_rng.values()):
        raise RunError(f"--resume {tr.out}: the checkpoint's learner streams do not match the run's "
                       f"learner_rng {tr.cfg.learner_rng!r}")
    tr.timers.t = dict(st["timers"])
