"""Where each agent's SAC learns: in the trainer's process, or in a process of its own.

Why: training time is SB3's gradient steps (docs/training.md), the two agents' learners
are independent given their replay buffers, and the machine has two cores. A
:class:`ProcessLearner` runs the vehicle's ``SAC.train()`` in a child process while the
trainer trains the pedestrian's, in lockstep: the child gets the transitions collected
since its last call, both train, the child sends back its actor's weights before the
next step. The acting actor is therefore never behind the one a single process would
have (no policy lag); the price is one pipe round trip per training call.

This module is the interface the trainer holds (``Learner``), the learner in the
trainer's process (``LocalLearner``) and the moves between the two kinds at the start
and end of ``run()`` (``start_processes``, ``stop_processes``). The child process is
:mod:`training.sac.learner_process`, the random streams :mod:`training.sac.learner_rng`
(why each learner has its own), the model operations both kinds share
:mod:`training.sac.model_ops`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np
from stable_baselines3 import SAC

from pedmujoco.envs.env import VEH
from training.runfolder.agents import save_model_atomic
from training.runfolder.hr_loss import BC_INFO
from training.runfolder.run_dir import RunError
from training.sac.learner_process import ProcessLearner
from training.sac.learner_rng import RngState, global_rng, set_global_rng
from training.sac.model_ops import save_with_buffer, train_model


class Learner(Protocol):
    model: SAC  # the acting model: its actor is always the learner's current one
    remote: bool  # trains in a process of its own

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: float,
            terminal: bool, bc_mean: np.ndarray | None = None) -> None: ...

    def start_train(self, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None: ...

    def finish_train(self) -> None: ...

    def rng_state(self) -> RngState | None: ...

    def save(self, zip_path: Path, buffer_path: Path | None) -> None: ...

    def save_model(self, path: Path) -> None: ...

    def close(self, keep: bool) -> None: ...


class LocalLearner:
    """The agent's SAC in the trainer's process; ``rng`` None = the shared global streams."""

    remote = False

    def __init__(self, model: SAC, rng: RngState | None) -> None:
        self.model, self.rng = model, rng

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: float,
            terminal: bool, bc_mean: np.ndarray | None = None) -> None:
        """One transition; ``bc_mean``: the human regulariser's BC target (hr_lambda > 0)."""
        buf = self.model.replay_buffer
        assert buf is not None
        buf.add(obs, next_obs, action, np.array([reward]), np.array([terminal]),
                [{} if bc_mean is None else {BC_INFO: bc_mean}])

    def start_train(self, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None:
        if self.rng is None:
            train_model(self.model, env_steps, total_steps, gradient_steps, batch_size)
            return
        outside = global_rng()
        set_global_rng(self.rng)
        try:
            train_model(self.model, env_steps, total_steps, gradient_steps, batch_size)
        finally:
            self.rng = global_rng()
            set_global_rng(outside)

    def finish_train(self) -> None:
        pass

    def rng_state(self) -> RngState | None:
        return self.rng

    def save(self, zip_path: Path, buffer_path: Path | None) -> None:
        save_with_buffer(self.model, zip_path, buffer_path)

    def save_model(self, path: Path) -> None:
        save_model_atomic(self.model, path)

    def close(self, keep: bool) -> None:
        pass




def start_processes(learners: dict[str, Learner], cfg: Any, spaces: dict[str, Any]) -> dict[str, Learner]:
    """``cfg.learner_processes`` 2: the vehicle's learner moves to a child process (its state
    goes with it); otherwise the learners as they are."""
    out = dict(learners)
    lv = out[VEH]
    if cfg.learner_processes == 2 and not getattr(lv, "remote", False):
        rng = lv.rng_state()
        if rng is None:
            raise RunError("learner_processes 2 needs each learner's own random stream (learner_rng 'own')")
        out[VEH] = ProcessLearner(lv.model, rng, spaces[VEH], cfg.torch_threads, VEH)
    return out


def stop_processes(learners: dict[str, Learner], keep: bool) -> dict[str, Learner]:
    """End every learner's child process; ``keep``: its whole state comes back into the
    trainer's model first (the trainer then holds the run as a single process would)."""
    out = dict(learners)
    for a, lr in learners.items():
        if isinstance(lr, ProcessLearner):
            lr.close(keep)
            out[a] = LocalLearner(lr.model, getattr(lr, "final_rng", None) if keep else None)
    return out
