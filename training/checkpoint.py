"""The trainer's checkpoint: models, replay buffers and the exact loop state, swapped in atomically.

Why explicit: ``--resume`` must continue as if the run had not stopped, so every
generator state, every counter and every running episode is saved. The simulator's
part is ``BatchSim.state_dict()`` (named arrays), not its pickled attributes, so a
rename inside the simulator cannot silently corrupt a checkpoint. Checkpoints of run
format version 1 pickled the simulator's ``__dict__``; they are refused with that said
(the run's final policies still load with ``training.policy.load_run``).
"""

from __future__ import annotations

import os
import pickle
import shutil
import tempfile
from collections import deque
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from stable_baselines3 import SAC

from training.agents import AgentSpaces, resolve_device
from training.run_dir import AGENTS, CHECKPOINT, RunError


class Trainer(Protocol):
    """What a checkpoint saves and restores of ``training.trainer.Trainer`` (the loop state)."""

    out: Path
    cfg: Any  # TrainConfig (its device)
    spaces: Any
    models: dict[str, SAC]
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
        "timers": tr.timers.t,
    }


def save_checkpoint(tr: Trainer) -> None:
    """Write everything to a fresh folder, then swap it in: never half a checkpoint."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{CHECKPOINT}.", dir=tr.out))
    try:
        for a in AGENTS:
            tr.models[a].save(tmp / f"{a}.zip")
            tr.models[a].save_replay_buffer(tmp / f"{a}_buffer.pkl")
        with open(tmp / STATE_FILE, "wb") as f:
            pickle.dump(trainer_state(tr), f, protocol=pickle.HIGHEST_PROTOCOL)
        final, old = tr.out / CHECKPOINT, tr.out / f"{CHECKPOINT}.old"
        if final.exists():
            if old.exists():
                shutil.rmtree(old)
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def load_checkpoint(tr: Trainer) -> None:
    """Restore models, buffers and the loop state of ``tr.out``'s last checkpoint into ``tr``."""
    ck = tr.out / CHECKPOINT
    if not (ck / STATE_FILE).exists():
        ck = tr.out / f"{CHECKPOINT}.old"
    if not (ck / STATE_FILE).exists():
        raise RunError(f"--resume {tr.out}: no checkpoint in it (checkpoint/{STATE_FILE})")
    with open(ck / STATE_FILE, "rb") as f:
        st = pickle.load(f)  # noqa: S301 - our own checkpoint
    version = st.get("checkpoint_version", 1)
    if version != CHECKPOINT_VERSION:
        raise RunError(f"--resume {tr.out}: checkpoint of run format version {version} (it pickled the "
                       f"simulator's attributes); this code resumes version {CHECKPOINT_VERSION} only. "
                       "Its final policies still load (training.policy.load_run); train a new run "
                       "to continue")
    tr.models = {}
    for a in AGENTS:
        m = SAC.load(ck / f"{a}.zip", env=AgentSpaces(*tr.spaces[a]),
                     device=resolve_device(tr.cfg.device))
        m.load_replay_buffer(ck / f"{a}_buffer.pkl")
        tr.models[a] = m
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
    tr.timers.t = dict(st["timers"])
