"""The trainer's collection: N episodes in their slots, both agents acting, one batched step at a time.

Why a module of its own: collecting is the loop's body, the only place transitions are
made and stored. Each batched step makes one actor call per agent (uniform actions
during warm-up), steps every slot of the :class:`pedmujoco.sim.batch.BatchSim` at once,
hands every live agent's transition to its own learner (with the rewards and terminal
flags of the run's time preference), records each episode that ended and starts a new
one in its slot from the run's seed stream. :class:`Collection` is a base of
:class:`training.sac.trainer.Trainer`, which sets the attributes declared here.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import torch
from stable_baselines3 import SAC

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import BatchSim, EpisodeDraws, draw_episode
from pedmujoco.task.variants import Variant
from pedmujoco.world.context import ContextReplay
from training.runfolder.agents import Spaces
from training.runfolder.context_starts import episode_start
from training.runfolder.run_dir import AGENTS
from training.runfolder.site import Site
from training.sac.hr_targets import BCTargets
from training.sac.learners import Learner
from training.sac.tb_log import TensorBoardLog
from training.sac.timers import Timers
from training.sac.warmup import draw_warmup, warmup_bounds
from training.settings.config import TrainConfig
from training.settings.time_preference import step_rewards, truncation_is_terminal


class Collection:
    """Episodes, acting and the batched step of the trainer (the loop state is the trainer's)."""

    cfg: TrainConfig
    variant: Variant
    site: Site
    sim: BatchSim
    spaces: Spaces
    models: dict[str, SAC]
    learners: dict[str, Learner]
    tb: TensorBoardLog
    hr: BCTargets | None  # the human regulariser's BC targets (None: hr_lambda 0)
    timers: Timers
    master: np.random.Generator
    warmup_rng: np.random.Generator
    env_steps: int
    episodes: int
    obs: dict[str, np.ndarray]
    ret: dict[str, np.ndarray]
    goal_step: dict[str, np.ndarray]
    recent: deque[dict[str, float]]
    window: list[dict[str, float]]
    _eval_contexts: list[ContextReplay | None]

    # --- episodes ------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator) -> EpisodeDraws:
        """The draws of an episode started from the run's start states, without context."""
        return draw_episode(rng, self.site.sampler, self.site.sim_cfg.max_steps)

    def _start(self, rng: np.random.Generator) -> tuple[EpisodeDraws, ContextReplay | None]:
        """An episode's draws and context: ``_draw`` in a run without context, else a data
        segment with its context or a KDE start (training.runfolder.context_starts)."""
        return episode_start(rng, self.site.sampler, self.variant, self.site.sim_cfg.max_steps,
                             self.site.context)

    def _reset_slot(self, i: int) -> None:
        seed = int(self.master.integers(2**63))
        self.sim.reset_one(i, *self._start(np.random.default_rng(seed)))
        for a in AGENTS:
            self.ret[a][i] = 0.0
            self.goal_step[a][i] = -1

    def _make_eval_draws(self) -> list[EpisodeDraws]:
        """Fixed start states for every evaluation, from a stream no training episode uses (in
        a run with context, started as the training episodes are: ``_eval_contexts``)."""
        rng = np.random.default_rng([self.cfg.seed, 2])
        starts = [self._start(np.random.default_rng(int(rng.integers(2**63))))
                  for _ in range(self.cfg.eval_episodes)]
        self._eval_contexts = [c for _, c in starts]
        return [d for d, _ in starts]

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
        # BC on the true state the observations were taken in (before the step moves it on).
        bc = self.hr.targets(sim) if self.hr is not None else None
        scaled: dict[str, np.ndarray] = {}
        for a in AGENTS:
            if self.env_steps < cfg.learning_starts:
                bounds = warmup_bounds(self.spaces[a][1], cfg.warmup)
                scaled[a] = draw_warmup(self.warmup_rng, bounds, cfg.n_envs)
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
                self.learners[a].add(self.obs[a][i], nxt[a][i], scaled[a][i], rewards[a][i], terminal[i],
                                     None if bc is None else bc[a][i])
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
            **({} if s.context is None else {"context_collision": float(s.context.collided[i])}),
            "ped_first": float(gp >= 0 and (gv < 0 or gp < gv)),
            "veh_first": float(gv >= 0 and (gp < 0 or gv < gp)),
        }
        self.recent.append(ep)
        self.window.append(ep)
        self.episodes += 1
