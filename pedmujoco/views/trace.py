"""The record of one simulated episode (:class:`EpisodeTrace`): states, beliefs, actions,
reward terms, parameters, outcome.

Why its own module: the views (``pedmujoco.views.render``, ``pedmujoco.views.record``,
``pedmujoco.envs.env_render``) read traces, and ``CrossingEnv.render()`` uses those views,
so the record must not import the env that ``pedmujoco.envs.episode.run_episode`` steps to
make one (that would be an import cycle env -> views -> env).

Indexing: state arrays have ``n_steps + 1`` rows (row 0 = after reset, row k =
after step k); action and reward arrays have ``n_steps`` rows (row k = the
action taken in state k and the reward received on reaching state k + 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pedmujoco.sim.config import SimConfig
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.start_states import StartState

STATE_FIELDS = (
    "t",  # s
    "ped_x", "ped_y",  # m
    "ped_speed",  # m/s
    "ped_heading",  # rad, from +y, positive towards +x
    "gaze",  # rad, relative to the body
    "veh_x", "veh_y",  # m, vehicle centre
    "veh_speed",  # m/s, towards -x
    "veh_accel",  # m/s^2, along the direction of travel
    "veh_x_est", "veh_x_var",  # pedestrian's belief of the vehicle centre x: m, m^2
    "veh_speed_est", "veh_speed_var",  # ... of its speed: m/s (>= 0 approaching), (m/s)^2
)
"""Scalar per-step state fields, each an array of shape (n_steps + 1,)."""


@dataclass
class EpisodeTrace:
    """A simulated episode, SI units, crossing frame (docs/design.md "Frame")."""

    variant: str
    dt: float  # s
    seed: int | None
    start: StartState
    config: SimConfig
    states: dict[str, np.ndarray]  # STATE_FIELDS -> (n_steps + 1,)
    ped_est: np.ndarray  # (n_steps + 1, 4): driver's belief of the pedestrian x, y (m), vx, vy (m/s)
    ped_var: np.ndarray  # (n_steps + 1, 4): its variances (m^2, (m/s)^2)
    ped_action: np.ndarray  # (n_steps, a_ped): speed (m/s), heading change (rad)[, gaze (rad)]
    veh_action: np.ndarray  # (n_steps, 1): target acceleration (m/s^2)
    ped_terms: dict[str, np.ndarray]  # PED_TERMS -> (n_steps,), 0 after the pedestrian left
    veh_terms: dict[str, np.ndarray]  # VEH_TERMS -> (n_steps,)
    params: dict[str, float]  # individual non-policy parameters of this episode
    population_mu: dict[str, float]
    population_sigma: dict[str, float]
    outcome: dict[str, bool] = field(default_factory=dict)  # collision, ped_at_goal, veh_at_goal, truncated
    # [, context_collision]
    context: ContextReplay | None = None  # the replayed road users, one row per state
    # (n_steps + 1 rows: where each is at state k, valid False where it has vanished); None
    # for an episode without context (docs/views.md "Context road users")

    @property
    def n_steps(self) -> int:
        return len(self.veh_action)

    def __getattr__(self, name: str) -> np.ndarray:
        # States read as attributes (trace.ped_x); only called when normal lookup fails.
        states = self.__dict__.get("states")
        if states is not None and name in states:
            return states[name]
        raise AttributeError(name)

    def gaze_heading(self) -> np.ndarray:
        """World gaze direction (rad, from +y, positive towards +x), (n_steps + 1,)."""
        return self.states["ped_heading"] + self.states["gaze"]

    def ped_return(self) -> float:
        return float(sum(v.sum() for v in self.ped_terms.values()))

    def veh_return(self) -> float:
        return float(sum(v.sum() for v in self.veh_terms.values()))
