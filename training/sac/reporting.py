"""What the trainer reports: evaluations, rerun recordings, progress rows, its clocks and outputs.

Why a module of its own: none of it changes what is learned. An evaluation runs the
deterministic actors on the fixed evaluation start states (:mod:`training.sac.evaluation`),
a rerun recording draws a few of those episodes, a progress row summarises the episodes
since the last one; they go to eval.csv, progress.csv, reward_curve.png and TensorBoard,
with the run's wall and CPU clocks (the learner processes' CPU included). The schedules
of :class:`training.sac.trainer.Trainer` call them; :class:`Reporting` is its base.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from pedmujoco.envs.env import PED, VEH
from pedmujoco.envs.episode import run_episode
from pedmujoco.sim.batch import BatchSim, EpisodeDraws
from pedmujoco.task.variants import Variant
from pedmujoco.views.record import record_rollouts
from training.loader import SACJointPolicy
from training.runfolder.run_dir import AGENTS
from training.sac.collect import Collection
from training.sac.evaluation import evaluate_policy_batch
from training.sac.learner_process import ProcessLearner
from training.sac.outputs import EVAL_FIELDS, PROGRESS_FIELDS, plot_reward_curve, with_context, write_csv


class Reporting(Collection):
    """Evaluation, reruns, progress rows, clocks and outputs of the trainer."""

    out: Path
    variant: Variant
    eval_sim: BatchSim
    _eval_draws: list[EpisodeDraws]
    progress_rows: list[dict[str, Any]]
    eval_rows: list[dict[str, Any]]
    wall_s: float
    cpu_s: float
    _t_start: float
    _c_start: float

    # --- models --------------------------------------------------------------------
    def _fields(self, base: tuple[str, ...]) -> tuple[str, ...]:
        """A table's columns: those of before, and in runs with context the context's."""
        return with_context(base, self.sim.context is not None)

    def grad_steps(self) -> int:
        return int(self.models[PED]._n_updates)

    # --- evaluation -----------------------------------------------------------------
    def evaluate(self) -> dict[str, Any]:
        """Deterministic actions on the fixed evaluation start states, all at once."""
        t0 = time.perf_counter()
        row = evaluate_policy_batch(self.eval_sim, self._eval_draws,
                                    lambda a, o: self._physical(a, self._scaled_actions(a, o, True)),
                                    self._eval_contexts)
        row.update(env_steps=self.env_steps, wall_s=self.wall_now(), cpu_s=self.cpu_now(),
                   grad_steps=self.grad_steps())
        self.eval_rows.append(row)
        write_csv(self.out / "eval.csv", self._fields(EVAL_FIELDS), self.eval_rows)
        self.tb.log_eval(self.models, row, self.env_steps)
        self.timers.add("evaluate", time.perf_counter() - t0)
        return row

    def record_rerun(self) -> Path:
        """Deterministic rollouts of the current policies, as a rerun recording (pedmujoco.views.record)."""
        t0 = time.perf_counter()
        pol = SACJointPolicy(self.models[PED], self.models[VEH], self.variant, self.site.sim_cfg,
                             self.out, {})
        traces = [run_episode(pol, seed=k, start_state=self._eval_draws[k].start,
                              config=self.site.sim_cfg)
                  for k in range(min(self.cfg.rerun_rollouts, len(self._eval_draws)))]
        path = record_rollouts(traces, self.out / "rerun" / f"step_{self.env_steps:09d}.rrd",
                               recording_name=f"{self.cfg.variant} seed {self.cfg.seed} "
                                              f"step {self.env_steps}")
        self.timers.add("rerun", time.perf_counter() - t0)
        return path

    # --- logging --------------------------------------------------------------------
    def wall_now(self) -> float:
        return self.wall_s + (time.perf_counter() - self._t_start)

    def cpu_now(self) -> float:
        """CPU seconds of the run: this process's and, during run(), its learner processes'."""
        remote = sum(lr.cpu_s for lr in self.learners.values() if isinstance(lr, ProcessLearner))
        return self.cpu_s + (time.process_time() - self._c_start) + remote

    def log_row(self) -> None:
        w = self.window or list(self.recent)
        mean = lambda k: float(np.mean([e[k] for e in w])) if w else float("nan")  # noqa: E731
        row = {"env_steps": self.env_steps, "wall_s": self.wall_now(), "cpu_s": self.cpu_now(),
               "episodes": self.episodes,
               "grad_steps": self.grad_steps(), "ped_return": mean("ped_return"),
               "veh_return": mean("veh_return"), "success_rate": mean("success"),
               "collision_rate": mean("collision"), "ped_first": mean("ped_first"),
               "veh_first": mean("veh_first"), "window_episodes": len(self.window)}
        if self.sim.context is not None:
            row["context_collision_rate"] = mean("context_collision")
        self.progress_rows.append(row)
        self.window = []
        self.tb.log(self.models, row, self.env_steps)
        write_csv(self.out / "progress.csv", self._fields(PROGRESS_FIELDS), self.progress_rows)

    def write_outputs(self) -> None:
        write_csv(self.out / "progress.csv", self._fields(PROGRESS_FIELDS), self.progress_rows)
        write_csv(self.out / "eval.csv", self._fields(EVAL_FIELDS), self.eval_rows)
        plot_reward_curve(self.out / "reward_curve.png", self.progress_rows, self.eval_rows,
                          title=f"{self.cfg.variant}, seed {self.cfg.seed}")
        for a in AGENTS:
            self.learners[a].save_model(self.out / f"{a}.zip")

