"""What one step's motion means: events -> reward terms -> termination, each a pure function.

Why split: detecting events (goals, the non-yield penalty, off-crossing), turning them
into the paper's reward terms, and deciding who has left and whether the episode ended
are three questions; as pure functions of arrays each can be tested on its own and none
changes the simulator's state (``BatchSim`` applies the results), in the spirit of
highway-env's ``_rewards`` / ``_is_terminated`` / ``_is_truncated``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pedmujoco.task.rewards import RewardConfig, comfort_cost, pedestrian_terms, vehicle_terms
from pedmujoco.task.variants import Variant
from pedmujoco.tools.numeric import any_true
from pedmujoco.world import zones
from pedmujoco.world.geometry import AgentDims, SiteGeometry
from pedmujoco.world.state import Live, PedState, VehState


class Events(NamedTuple):
    """What happened this step, (N,) bool each."""

    ped_arrived: np.ndarray  # a live pedestrian reached the goal without a collision
    veh_arrived: np.ndarray
    nonyield: np.ndarray  # the vehicle entered the zone while a pedestrian was near (once)
    off_crossing: np.ndarray  # a live pedestrian on the road outside the zebra
    collided: np.ndarray  # contact this step (live episodes only)
    veh_in_zone: np.ndarray  # latch: the vehicle is in the non-yield zone now
    nonyield_given: np.ndarray  # latch: the non-yield penalty has been given in this episode
    context_collided: np.ndarray | None = None  # the vehicle touched a context body this step
    # (live episodes; None in a run without context)

    @property
    def veh_collided(self) -> np.ndarray:
        """The vehicle hit someone this step: the pedestrian or a context body."""
        return self.collided if self.context_collided is None else self.collided | self.context_collided


class Termination(NamedTuple):
    ped_done: np.ndarray  # latch: the pedestrian has left (goal)
    veh_done: np.ndarray
    collided: np.ndarray  # latch: the episode had a collision
    ended: np.ndarray  # latch: the episode is over
    ped_left_now: np.ndarray  # the pedestrian left this step (goal or episode end)
    veh_left_now: np.ndarray
    truncated: np.ndarray  # ended this step by the time limit
    ended_now: np.ndarray


def detect_events(g: SiteGeometry, dims: AgentDims, ped: PedState, veh: VehState, collided: np.ndarray,
                  live: Live, context_collided: np.ndarray | None = None) -> Events:
    """Events of a step from the new positions (m) and the previous latches (``ped.done``,
    ``veh.in_zone``, ``veh.nonyield_given``); the records are read, not changed.
    ``context_collided``: the vehicle touched a context body (runs with context)."""
    no_collision = ~collided
    ped_arrived = live.ped & zones.ped_at_goal(ped.y, g) & no_collision
    veh_free = no_collision if context_collided is None else ~(collided | context_collided)
    veh_arrived = live.veh & zones.veh_at_goal(veh.x, g, dims) & veh_free
    in_zone = zones.veh_in_nonyield_zone(veh.x, g, dims)
    entering = in_zone & ~veh.in_zone & live.veh & ~veh.nonyield_given
    if any_true(entering):  # rare: only the step the vehicle enters the zone
        nonyield = entering & zones.ped_near_crossing(ped.x, ped.y, g) & ~ped.done
    else:
        nonyield = entering
    off = live.ped & zones.ped_on_road_off_crossing(ped.x, ped.y, g)
    return Events(ped_arrived, veh_arrived, nonyield, off, collided, in_zone, veh.nonyield_given | nonyield,
                  context_collided)


class EpisodeCosts(NamedTuple):
    """The opt-in reward coefficients of a step, (N,) each, or None where the variant keeps the
    paper's fixed reward (``RewardConfig.arrive_time_cost``, no comfort term)."""

    ped_time: np.ndarray | None = None  # 1/s
    veh_time: np.ndarray | None = None  # 1/s
    veh_comfort: np.ndarray | None = None  # the step's comfort cost (reward units)


_NO_COSTS = EpisodeCosts()


def episode_costs(v: Variant, value: Callable[[str], np.ndarray], veh_accel: np.ndarray, dt: float,
                  veh_live: np.ndarray) -> EpisodeCosts:
    """The coefficients the variant draws per episode, read by name (``BatchSim.episode_value``)."""
    if not (v.time_cost or v.veh_comfort):
        return _NO_COSTS  # the paper's variants: nothing drawn, nothing built each step
    comfort = comfort_cost(veh_accel, value("c_comfort_veh"), dt, veh_live) if v.veh_comfort else None
    if v.time_cost:
        return EpisodeCosts(value("c_time_ped"), value("c_time_veh"), comfort)
    return EpisodeCosts(veh_comfort=comfort)


def reward_terms(cfg: RewardConfig, t: np.ndarray, ev: Events, dy: np.ndarray, effort: np.ndarray,
                 live: Live, costs: EpisodeCosts = _NO_COSTS
                 ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Both agents' named reward terms. ``dy`` (m) and ``effort`` (J/kg, weighted) are
    already 0 for a pedestrian who has left; ``costs``: the opt-in coefficients."""
    ped = pedestrian_terms(cfg, t, ev.ped_arrived, dy, effort, ev.off_crossing, ev.collided & live.ped,
                           costs.ped_time)
    # A context collision costs the driver what hitting the pedestrian does (one term, "collision").
    veh = vehicle_terms(cfg, t, ev.veh_arrived, ev.nonyield, ev.veh_collided & live.veh, costs.veh_time,
                        costs.veh_comfort)
    return ped, veh


def terminate(ev: Events, live: Live, ped: PedState, veh: VehState, steps: np.ndarray, max_steps: int,
              collided: np.ndarray, ended: np.ndarray) -> Termination:
    """New done/ended latches from the previous ones (``ped.done``, ``veh.done``, ``collided``,
    ``ended``): a collision (with the pedestrian or a context body) ends the episode, both at
    their goals end it, and the time limit truncates it. ``collided`` latches the pedestrian's."""
    ped_done = ped.done | ev.ped_arrived
    veh_done = veh.done | ev.veh_arrived
    both_done = ped_done & veh_done
    hit = ev.veh_collided
    truncated = live.episode & ~hit & (steps >= max_steps) & ~both_done
    ended_now = live.episode & (hit | truncated | both_done)
    return Termination(ped_done, veh_done, collided | ev.collided, ended | ended_now,
                       live.ped & (ev.ped_arrived | ended_now), live.veh & (ev.veh_arrived | ended_now),
                       truncated, ended_now)
