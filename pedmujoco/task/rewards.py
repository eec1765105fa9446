"""Both reward functions as sums of named terms (paper, "Reward function").

Every term is returned, also when it is zero, so ``infos`` always holds the same
keys and a test can check that the terms add up to the reward.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

PED_TERMS = ("arrive", "move", "walk", "off", "collision")
VEH_TERMS = ("arrive", "nonyield", "collision", "comfort")


@dataclass(frozen=True)
class RewardConfig:
    arrive_base: float = 40.0  # reward on reaching the goal
    arrive_time_cost: float = 0.5  # per second of simulation time at arrival
    collision: float = -40.0
    nonyield: float = -30.0  # once, entering the zone while a pedestrian is near
    off_crossing: float = -0.2  # per step on the road outside the zebra


def pedestrian_terms(
    cfg: RewardConfig,
    t: np.ndarray,
    arrived: np.ndarray,
    dy: np.ndarray,
    effort_weighted: np.ndarray,
    off_crossing: np.ndarray,
    collided: np.ndarray,
    time_cost: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """r_ped = arrive + move + walk + off + collision; ``effort_weighted`` is w_ped * U (J/kg);
    ``time_cost`` (1/s, per episode) replaces ``cfg.arrive_time_cost`` in variants that draw it."""
    c_time = cfg.arrive_time_cost if time_cost is None else time_cost
    return {
        "arrive": arrived * (cfg.arrive_base - c_time * t),
        "move": dy,
        "walk": -effort_weighted,
        "off": off_crossing * cfg.off_crossing,
        "collision": collided * cfg.collision,
    }


def vehicle_terms(
    cfg: RewardConfig,
    t: np.ndarray,
    arrived: np.ndarray,
    nonyield: np.ndarray,
    collided: np.ndarray,
    time_cost: np.ndarray | None = None,
    comfort: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """r_veh = arrive + nonyield + collision + comfort. ``time_cost`` as for the pedestrian;
    ``comfort`` is the step's comfort cost (``comfort_cost``), 0 in the paper's variants."""
    c_time = cfg.arrive_time_cost if time_cost is None else time_cost
    return {
        "arrive": arrived * (cfg.arrive_base - c_time * t),
        "nonyield": nonyield * cfg.nonyield,
        "collision": collided * cfg.collision,
        "comfort": -comfort if comfort is not None else np.zeros(np.shape(arrived)),
    }


def comfort_cost(accel: np.ndarray, coef: np.ndarray, dt: float, live: np.ndarray) -> np.ndarray:
    """c_comfort_veh * a^2 * dt for a live vehicle (a in m/s^2, dt in s): the integral of a
    quadratic discomfort over the step, 0 at constant speed (docs/environment.md)."""
    return live * coef * accel * accel * dt


def total(terms: dict[str, np.ndarray]) -> np.ndarray:
    """The reward: the plain sum of its named terms, as a new float array."""
    values = list(terms.values())
    if len(values) == 1:  # reduce would hand back the term itself, not a new array
        return np.array(values[0], dtype=float)
    return functools.reduce(np.add, values)
