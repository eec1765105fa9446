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
from pedmujoco.envs.episode import run_episode
from pedmujoco.sim.batch import BatchSim, EpisodeDraws, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.views.record import record_rollouts
from pedmujoco.world.scene import CrossingScene
from training.loader import SACJointPolicy
from training.runfolder.agents import agent_spaces, make_model
from training.runfolder.checkpoint import RECENT, load_checkpoint, save_checkpoint
from training.runfolder.run_dir import AGENTS
from training.runfolder.site import Site
from training.sac.evaluation import evaluate_policy_batch
from training.sac.learner_process import ProcessLearner
from training.sac.learner_rng import learner_stream
from training.sac.learners import Learner, LocalLearner, start_processes, stop_processes
from training.sac.outputs import EVAL_FIELDS, PROGRESS_FIELDS, plot_reward_curve, write_csv
from training.sac.schedules import EveryMinutes, EveryNSteps, Schedule, StopAfterMinutes, first_stop
from training.sac.tb_log import TensorBoardLog
from training.settings.config import TrainConfig
from training.settings.time_preference import step_rewards, truncation_is_terminal


class Timers:
    """Wall-clock per phase of the loop (the profile the benchmark reports), seconds."""

    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, name: str, dt: float) -> None:
        self.t[name] = self.t.get(name, 0.0) + dt


class Trainer:
    """The collection-and-training loop over N parallel joint episodes."""

    def __init__(self, cfg: TrainConfig, out: Path, site: Site, resume: bool = False,
                 progress: bool = True) -> None:
        self.cfg, self.out, self.site = cfg, Path(out), site
        self.progress = progress
        self.variant = get_variant(cfg.variant)
        torch.set_num_threads(cfg.torch_threads)
        sc = site.sim_cfg
        self.scene = CrossingScene(sc.geometry, sc.dims)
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
        if resume:
            load_checkpoint(self)
        else:
            self.models = {a: make_model(cfg, *self.spaces[a], seed=cfg.seed + k)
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

    # --- models --------------------------------------------------------------------
    def grad_steps(self) -> int:
        return int(self.models[PED]._n_updates)

    # --- episodes ------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator) -> EpisodeDraws:
        return draw_episode(rng, self.site.sampler, self.site.sim_cfg.max_steps)

    def _reset_slot(self, i: int) -> None:
        seed = int(self.master.integers(2**63))
        self.sim.reset_one(i, self._draw(np.random.default_rng(seed)))
        for a in AGENTS:
            self.ret[a][i] = 0.0
            self.goal_step[a][i] = -1

    def _make_eval_draws(self) -> list[EpisodeDraws]:
        """Fixed start states for every evaluation, from a stream no training episode uses."""
        rng = np.random.default_rng([self.cfg.seed, 2])
        return [self._draw(np.random.default_rng(int(rng.integers(2**63))))
                for _ in range(self.cfg.eval_episodes)]

    # --- acting --------------------------------------------------------------------
    def _scaled_actions(self, agent: str, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions in SB3's [-1, 1] space (what the replay buffer stores)."""
        with torch.no_grad():
            t = torch.as_tensor(obs, dtype=torch.float32)
            return self.models[agent].actor(t, deterministic=deterministic).numpy().astype(np.float64)

    def _physical(self, agent: str, scaled: np.ndarray) -> np.ndarray:
        return self.models[agent].policy.unscale_action(scaled)

    # --- one batched step -----------------------------------------------------------
    def step(self) -> None:
        sim, cfg = self.sim, self.cfg
        t0 = time.perf_counter()
        live = ~sim.ended
        was_live = {PED: live & ~sim.ped.done, VEH: live & ~sim.veh.done}
        scaled: dict[str, np.ndarray] = {}
        for a in AGENTS:
            dim = self.spaces[a][1].shape[0]
            if self.env_steps < cfg.learning_starts:
                scaled[a] = self.warmup_rng.uniform(-1.0, 1.0, (cfg.n_envs, dim))
            else:
                scaled[a] = self._scaled_actions(a, self.obs[a], deterministic=False)
        t1 = time.perf_counter()
        info = sim.step(self._physical(PED, scaled[PED]), self._physical(VEH, scaled[VEH]))
        nxt = dict(zip(AGENTS, sim.observe(), strict=True))
        t2 = time.perf_counter()
        rewards = dict(zip(AGENTS, step_rewards(cfg.time_preference, cfg.gamma, sim.steps, info),
                           strict=True))  # what the learners store; the logged returns stay the env's
        dones = {PED: info.ped_done, VEH: info.veh_done}
        cut_ends = truncation_is_terminal(cfg.time_preference)
        for a in AGENTS:
            # Terminal (no bootstrap) when the agent left for a goal or a collision; a time-limit
            # truncation keeps bootstrapping, as SB3's TimeLimit handling does, unless the
            # objective makes the time limit part of the task (training.settings.time_preference).
            terminal = dones[a] if cut_ends else dones[a] & ~info.truncated
            for i in np.flatnonzero(was_live[a]):
                self.learners[a].add(self.obs[a][i], nxt[a][i], scaled[a][i], rewards[a][i], terminal[i])
            self.ret[a] += np.where(was_live[a], info.ped_reward if a == PED else info.veh_reward, 0.0)
        self.tb.add_step(info, was_live)
        t3 = time.perf_counter()
        now = self.sim.steps
        for a, arrived in ((PED, sim.ped.done & ~sim.collided), (VEH, sim.veh.done & ~sim.collided)):
            newly = arrived & (self.goal_step[a] < 0)
            self.goal_step[a][newly] = now[newly]
        for slot in np.flatnonzero(info.ended).tolist():
            self._record_episode(slot)
            self.tb.end_episode(slot)
            self._reset_slot(slot)
        if info.ended.any():
            o_ped, o_veh = sim.observe()
            nxt = {PED: o_ped, VEH: o_veh}
        self.obs = nxt
        self.env_steps += cfg.n_envs
        t4 = time.perf_counter()
        self.timers.add("act", t1 - t0)
        self.timers.add("simulate", t2 - t1)
        self.timers.add("replay_add", t3 - t2)
        self.timers.add("episode_reset", t4 - t3)

    def _record_episode(self, i: int) -> None:
        s = self.sim
        gp, gv = self.goal_step[PED][i], self.goal_step[VEH][i]
        ep = {
            "ped_return": float(self.ret[PED][i]), "veh_return": float(self.ret[VEH][i]),
            "success": float(gp >= 0 and gv >= 0 and not s.collided[i]),
            "collision": float(s.collided[i]),
            "ped_first": float(gp >= 0 and (gv < 0 or gp < gv)),
            "veh_first": float(gv >= 0 and (gp < 0 or gv < gp)),
        }
        self.recent.append(ep)
        self.window.append(ep)
        self.episodes += 1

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

    # --- evaluation -----------------------------------------------------------------
    def evaluate(self) -> dict[str, Any]:
        """Deterministic actions on the fixed evaluation start states, all at once."""
        t0 = time.perf_counter()
        row = evaluate_policy_batch(self.eval_sim, self._eval_draws,
                                    lambda a, o: self._physical(a, self._scaled_actions(a, o, True)))
        row.update(env_steps=self.env_steps, wall_s=self.wall_now(), cpu_s=self.cpu_now(),
                   grad_steps=self.grad_steps())
        self.eval_rows.append(row)
        write_csv(self.out / "eval.csv", EVAL_FIELDS, self.eval_rows)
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
        self.progress_rows.append(row)
        self.window = []
        self.tb.log(self.models, row, self.env_steps)
        write_csv(self.out / "progress.csv", PROGRESS_FIELDS, self.progress_rows)

    def write_outputs(self) -> None:
        write_csv(self.out / "progress.csv", PROGRESS_FIELDS, self.progress_rows)
        write_csv(self.out / "eval.csv", EVAL_FIELDS, self.eval_rows)
        plot_reward_curve(self.out / "reward_curve.png", self.progress_rows, self.eval_rows,
                          title=f"{self.cfg.variant}, seed {self.cfg.seed}")
        for a in AGENTS:
            self.learners[a].save_model(self.out / f"{a}.zip")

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
