"""The collection-and-training loop: N joint episodes, two SAC models, one batched step at a time.

Two Stable-Baselines3 ``SAC`` models, one per agent, fed from the same joint episodes
(paper, "Reinforcement learning algorithm"; docs/design.md "Training"). The episodes run
``n_envs`` at a time through :class:`pedmujoco.sim.batch.BatchSim` (the core of
``CrossingEnv``), so each batched step makes one actor call per agent. Every live
agent's transition goes into its own model's replay buffer, and both models are
trained by their own ``SAC.train()`` in the same loop: no SAC code here, no frozen
phases, no repeated ``learn()`` calls (which would reset SB3's state). What happens
every N steps (log, rerun, evaluation, checkpoint) and when the loop stops are the
objects of :mod:`training.sac.schedules`.

This module is the loop: its state, the training calls, the schedules, the checkpoints
and the stop at a safe point. The batched step is :mod:`training.sac.collect`
(``Trainer.step``), what the loop reports :mod:`training.sac.reporting`; both are
bases of :class:`Trainer`, so every method and attribute stays the trainer's (the
checkpoint and the tests read them there).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import BatchSim
from pedmujoco.sim.context import context_slots
from pedmujoco.task.variants import get_variant
from pedmujoco.world.scene import CrossingScene
from training.runfolder.agents import agent_spaces, make_model
from training.runfolder.checkpoint import RECENT, load_checkpoint, save_checkpoint
from training.runfolder.run_dir import AGENTS
from training.runfolder.site import Site
from training.sac.hr_targets import BC_DIMS, BCTargets
from training.sac.learner_rng import learner_stream
from training.sac.learners import Learner, LocalLearner, start_processes, stop_processes
from training.sac.reporting import Reporting
from training.sac.schedules import EveryMinutes, EveryNSteps, Schedule, StopAfterMinutes, first_stop
from training.sac.tb_log import TensorBoardLog
from training.sac.timers import Timers
from training.settings.config import TrainConfig


class Trainer(Reporting):
    """The collection-and-training loop over N parallel joint episodes."""

    def __init__(self, cfg: TrainConfig, out: Path, site: Site, resume: bool = False,
                 progress: bool = True) -> None:
        self.cfg, self.out, self.site = cfg, Path(out), site
        self.progress = progress
        self.variant = get_variant(cfg.variant)
        torch.set_num_threads(cfg.torch_threads)
        sc = site.sim_cfg
        self.scene = CrossingScene(sc.geometry, sc.dims, context_slots=context_slots(sc))  # runs with
        # context: the replayed bodies the vehicle can hit (none without, the scene of before)
        self.sim = BatchSim(cfg.n_envs, self.variant, sc, self.scene)
        self.spaces = agent_spaces(cfg, sc)
        self.timers = Timers()
        n = cfg.n_envs
        # Loop state (all of it goes into the checkpoint).
        self.env_steps = 0
        self.episodes = 0
        self.wall_s = 0.0
        self.cpu_s = 0.0  # process CPU seconds: the time an unloaded machine would need
        self.master = np.random.default_rng(cfg.seed)  # one seed per training episode
        self.warmup_rng = np.random.default_rng([cfg.seed, 1])  # uniform warm-up actions
        self.ret = {PED: np.zeros(n), VEH: np.zeros(n)}
        self.goal_step = {PED: np.full(n, -1), VEH: np.full(n, -1)}
        self.recent: deque[dict[str, float]] = deque(maxlen=RECENT)
        self.window: list[dict[str, float]] = []
        self.progress_rows: list[dict[str, Any]] = []
        self.eval_rows: list[dict[str, Any]] = []
        self.bar: Any = None  # tqdm progress bar while run() is running
        # Order matters: the first stop reason ends the round (training.sac.schedules).
        self.every = [EveryNSteps("log", cfg.log_every, self._on_log),
                      EveryNSteps("rerun", cfg.rerun_every, self._on_rerun),
                      EveryNSteps("eval", cfg.eval_every, self._on_eval),
                      EveryNSteps("checkpoint", cfg.checkpoint_every, self._on_checkpoint)]
        self.checkpoint_clock = EveryMinutes("checkpoint_wall", cfg.checkpoint_minutes,
                                             self._on_checkpoint)
        self.schedules: list[Schedule] = [
            *self.every[:3],
            StopAfterMinutes("wall", cfg.max_minutes, self.wall_now, "time limit"),
            StopAfterMinutes("cpu", cfg.max_cpu_minutes, self.cpu_now, "CPU-time limit"),
            self.every[3], self.checkpoint_clock]
        self.stop_reason = ""
        self.stop_signal = ""  # set by the SIGTERM/SIGINT handler of run(), read at the safe point
        self._t_start = time.perf_counter()
        self._c_start = time.process_time()
        self._eval_draws = self._make_eval_draws()
        self.eval_sim = BatchSim(cfg.eval_episodes, self.variant, sc, self.scene)
        self.learner_rng: dict[str, Any] = {a: None for a in AGENTS}  # set by load_checkpoint
        # The human regulariser's BC policy (issue 32), loaded and checked before any model.
        self.hr = BCTargets(cfg.hr_bc, sc, self.spaces) if cfg.hr_lambda > 0 else None
        if resume:
            load_checkpoint(self)
        else:
            self.models = {a: make_model(cfg, *self.spaces[a], seed=cfg.seed + k,
                                         bc_dims=BC_DIMS[a] if self.hr is not None else 0)
                           for k, a in enumerate(AGENTS)}
            if cfg.learner_rng == "own":
                self.learner_rng = {a: learner_stream(cfg.seed, k) for k, a in enumerate(AGENTS)}
            for i in range(n):
                self._reset_slot(i)
        self.learners: dict[str, Learner] = {a: LocalLearner(self.models[a], self.learner_rng[a])
                                             for a in AGENTS}  # a process of its own during run()
        self.tb = TensorBoardLog(self.out, n, enabled=cfg.tensorboard)  # SB3's loggers, per agent
        self.tb.attach(self.models)
        self.obs = dict(zip(AGENTS, self.sim.observe(), strict=True))

    # --- training -------------------------------------------------------------------
    def train(self) -> None:
        """Both models' ``SAC.train()``: a learner in a process of its own starts first, so it
        trains while this process trains the other (training.sac.learners)."""
        t0 = time.perf_counter()
        order = sorted(AGENTS, key=lambda a: not self.learners[a].remote)
        for a in order:
            self.learners[a].start_train(self.env_steps, self.cfg.steps, self.cfg.gradient_steps,
                                         self.cfg.batch_size)
        for a in order:
            self.learners[a].finish_train()
        self.timers.add("gradient", time.perf_counter() - t0)

    # --- checkpoints ----------------------------------------------------------------
    def save_checkpoint(self) -> None:
        """Models, replay buffers and loop state (training.runfolder.checkpoint), then the outputs."""
        t0 = time.perf_counter()
        save_checkpoint(self)
        self.write_outputs()
        self.checkpoint_clock.restart()
        self.timers.add("checkpoint", time.perf_counter() - t0)

    # --- schedules (training.sac.schedules) -----------------------------------------------
    def _on_log(self) -> None:
        self.log_row()
        if self.bar is not None and self.recent:
            r = list(self.recent)
            self.bar.set_postfix(success=f"{np.mean([e['success'] for e in r]):.2f}",
                                 collision=f"{np.mean([e['collision'] for e in r]):.2f}",
                                 eval=f"{self.eval_rows[-1]['success_rate']:.2f}" if self.eval_rows else "-")

    def _on_rerun(self) -> None:
        self.record_rerun()

    def _on_eval(self) -> str | None:
        row = self.evaluate()
        target = self.cfg.stop_success
        if target > 0 and row["success_rate"] >= target:
            return f"evaluation success {row['success_rate']:.3f} >= {target}"
        return None

    def _on_checkpoint(self) -> None:
        self.save_checkpoint()

    # --- the loop -------------------------------------------------------------------
    def _request_stop(self, signum: int, frame: Any) -> None:
        """SIGTERM / SIGINT: only note it; the loop stops at its safe point (see :meth:`run`)."""
        if not self.stop_signal:
            self.stop_signal = signal.Signals(signum).name
            print(f"\n{self.stop_signal}: stopping after this step, then writing a checkpoint "
                  "(further signals are ignored until it is written; kill -9 abandons it)",
                  file=sys.stderr)

    def _install_handlers(self) -> dict[int, Any]:
        """Defer SIGTERM and SIGINT for the loop (main thread only, where Python allows it).

        SIGINT explicitly too: a job started in the background (nohup ... &) inherits it
        ignored. Deferred because an interrupt raised inside a step or between the two
        models' train() calls would checkpoint a torn state (issue 12, item 3)."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, self._request_stop) for s in (signal.SIGTERM, signal.SIGINT)}

    def run(self) -> str:
        """Train until ``steps`` (or a stop rule, or a signal); returns why it stopped.

        The safe point is the end of a loop iteration: the batched step, both models'
        training and the schedules have all run, so the checkpoint holds a state an
        uninterrupted run also passes through and a resumed run is bit-identical to it."""
        cfg = self.cfg
        self._t_start, self._c_start = time.perf_counter(), time.process_time()
        self.checkpoint_clock.restart()
        self.stop_signal = ""
        bar = None
        if self.progress:
            bar = tqdm(total=cfg.steps, initial=min(self.env_steps, cfg.steps), unit="step",
                       dynamic_ncols=True, desc=f"{cfg.variant} seed {cfg.seed}")
        self.bar = bar
        batch_step = self.env_steps // cfg.n_envs
        prev = self._install_handlers()
        finished = False
        try:
            self.learners = start_processes(self.learners, cfg, self.spaces)
            try:
                while self.env_steps < cfg.steps:
                    self.step()
                    batch_step += 1
                    if self.env_steps > cfg.learning_starts and batch_step % cfg.train_every == 0:
                        self.train()
                    if bar is not None:
                        bar.update(cfg.n_envs)
                    reason = first_stop(self.schedules, self.env_steps)
                    if reason:
                        self.stop_reason = reason
                        break
                    if self.stop_signal:  # the safe point
                        self.stop_reason = "interrupted"
                        break
                else:
                    self.stop_reason = f"reached {cfg.steps} steps"
            finally:
                if bar is not None:
                    bar.close()
                self.bar = None
            if self.stop_reason == "interrupted":
                print(f"interrupted at {self.env_steps} steps: writing a checkpoint...", file=sys.stderr)
            if self.window:  # the curve ends where training stopped
                self.log_row()
            self.wall_s, self._t_start = self.wall_now(), time.perf_counter()
            self.cpu_s, self._c_start = self.cpu_now(), time.process_time()
            self.save_checkpoint()
            finished = True
        finally:
            self.learners = stop_processes(self.learners, keep=finished)
            for s, h in prev.items():
                signal.signal(s, h)
        return self.stop_reason
