"""TensorBoard scalars of a run, per agent: SB3's own and the trainer's.

Why SB3's logger: each SAC model already records its losses and entropy coefficient
(``train/*``) into its ``Logger``; pointing that logger at ``RUN/tensorboard/<agent>``
(``stable_baselines3.common.logger.configure``) puts SB3's scalars and the trainer's
own in the same event files, on the same step axis (joint environment steps), so
``tensorboard --logdir RUN/tensorboard`` shows both agents side by side.

The trainer's scalars, per agent (``own`` = that agent's):

- ``rollout/success_rate``, ``rollout/collision_rate``, ``rollout/ped_return``,
  ``rollout/veh_return``, ``rollout/ep_return`` (own): the training episodes that ended
  since the last log row (the numbers of progress.csv);
- ``reward/<term>``: the own reward terms summed over an episode, mean over those
  episodes (pedmujoco.task.rewards names the terms);
- ``eval/success_rate``, ``eval/collision_rate``, ``eval/goal_rate`` (own),
  ``eval/ep_return`` (own): each deterministic evaluation (the numbers of eval.csv).

Disabled (``--no-tensorboard``), the loggers keep SB3's records in memory and write
nothing. The per-episode term sums are not checkpointed: after a resume the episodes
that were running start their sums at 0 (only the first window's ``reward/*`` is short).
"""

from __future__ import annotations

from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import StepInfo
from training.runfolder.run_dir import AGENTS

TENSORBOARD_DIR = "tensorboard"
_OWN = {PED: "ped", VEH: "veh"}


class TensorBoardLog:
    """The run's per-agent loggers and the episode sums of the reward terms."""

    def __init__(self, out: Path, n_envs: int, enabled: bool = True) -> None:
        self.out, self.n_envs, self.enabled = Path(out), int(n_envs), bool(enabled)
        self.sums: dict[str, dict[str, np.ndarray]] = {a: {} for a in AGENTS}  # per slot, running
        self.window: dict[str, dict[str, list[float]]] = {a: {} for a in AGENTS}  # ended episodes

    def attach(self, models: dict[str, SAC]) -> None:
        """Point each model's SB3 logger at ``RUN/tensorboard/<agent>`` (or at memory only)."""
        if self.enabled and find_spec("tensorboard") is None:
            raise RuntimeError("the tensorboard package is not installed (it is a dependency of "
                               "pedmujoco: pip install tensorboard), or train with --no-tensorboard")
        for a in AGENTS:
            if self.enabled:
                models[a].set_logger(configure(str(self.out / TENSORBOARD_DIR / a), ["tensorboard"]))
            else:
                models[a].set_logger(configure(None, []))

    def add_step(self, info: StepInfo, was_live: dict[str, np.ndarray]) -> None:
        """Add one batched step's reward terms to the running episode sums (live agents only)."""
        if not self.enabled:
            return
        for a, terms in ((PED, info.ped_terms), (VEH, info.veh_terms)):
            s = self.sums[a]
            for name, v in terms.items():
                acc = s.setdefault(name, np.zeros(self.n_envs))
                acc += np.where(was_live[a], v, 0.0)

    def end_episode(self, slot: int) -> None:
        """Move slot ``slot``'s sums into the window of ended episodes and reset them."""
        if not self.enabled:
            return
        for a in AGENTS:
            for name, acc in self.sums[a].items():
                self.window[a].setdefault(name, []).append(float(acc[slot]))
                acc[slot] = 0.0

    def log(self, models: dict[str, SAC], row: dict[str, Any], env_steps: int) -> None:
        """One progress.csv row (and the window's reward terms) for both agents, then dump."""
        for a in AGENTS:
            lg = models[a].logger
            for k in ("ped_return", "veh_return", "success_rate", "collision_rate"):
                lg.record(f"rollout/{k}", row[k])
            lg.record("rollout/ep_return", row[f"{_OWN[a]}_return"])
            for name, vals in self.window[a].items():
                if vals:
                    lg.record(f"reward/{name}", float(np.mean(vals)))
            self.window[a] = {}
            lg.dump(env_steps)

    def log_eval(self, models: dict[str, SAC], row: dict[str, Any], env_steps: int) -> None:
        """One evaluation (an eval.csv row) for both agents, then dump."""
        for a in AGENTS:
            lg = models[a].logger
            lg.record("eval/success_rate", row["success_rate"])
            lg.record("eval/collision_rate", row["collision_rate"])
            lg.record("eval/goal_rate", row[f"{_OWN[a]}_goal_rate"])
            lg.record("eval/ep_return", row[f"{_OWN[a]}_return"])
            lg.dump(env_steps)
