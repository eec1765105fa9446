"""Deterministic evaluation of both agents on fixed start states, all episodes in one batch.

Why batched: an evaluation of 200 episodes is one ``BatchSim`` stepped to the end with
one actor call per agent and step, so training can evaluate often without slowing down.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import BatchSim, EpisodeDraws
from pedmujoco.world.context import ContextReplay

Act = Callable[[str, np.ndarray], np.ndarray]
"""``act(agent, obs (N, k)) -> physical actions (N, a)``."""


def evaluate_policy_batch(sim: BatchSim, draws: Sequence[EpisodeDraws], act: Act,
                          contexts: Sequence[ContextReplay | None] | None = None) -> dict[str, Any]:
    """Run len(draws) episodes at once with ``act(agent, obs) -> physical actions``, each
    replaying its ``contexts`` entry (runs with context; then the row has the share of
    episodes ended by a context collision too)."""
    n = len(draws)
    for i, d in enumerate(draws):
        sim.reset_one(i, d, None if contexts is None else contexts[i])
    ret = {PED: np.zeros(n), VEH: np.zeros(n)}
    goal = {PED: np.full(n, -1), VEH: np.full(n, -1)}
    while not sim.ended.all():
        o_ped, o_veh = sim.observe()
        was = {PED: ~sim.ended & ~sim.ped.done, VEH: ~sim.ended & ~sim.veh.done}
        info = sim.step(act(PED, o_ped), act(VEH, o_veh))
        ret[PED] += np.where(was[PED], info.ped_reward, 0.0)
        ret[VEH] += np.where(was[VEH], info.veh_reward, 0.0)
        for a, arrived in ((PED, sim.ped.done & ~sim.collided), (VEH, sim.veh.done & ~sim.collided)):
            newly = arrived & (goal[a] < 0)
            goal[a][newly] = sim.steps[newly]
    gp, gv = goal[PED], goal[VEH]
    both = (gp >= 0) & (gv >= 0) & ~sim.collided
    extra = {} if sim.context is None else {"context_collision_rate": float(sim.context.collided.mean())}
    return {
        "success_rate": float(both.mean()), "collision_rate": float(sim.collided.mean()),
        "ped_goal_rate": float((gp >= 0).mean()), "veh_goal_rate": float((gv >= 0).mean()),
        "ped_return": float(ret[PED].mean()), "veh_return": float(ret[VEH].mean()),
        "ped_first": float(((gp >= 0) & ((gv < 0) | (gp < gv))).mean()),
        "veh_first": float(((gv >= 0) & ((gp < 0) | (gv < gp))).mean()), **extra,
    }
