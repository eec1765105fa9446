"""``Rollouts``: the trajectories an evaluation scores, simulated or replayed, one row per rollout.

Why a module of its own: the record is what the rollout evaluator
(:mod:`fitting.evaluation.rollout`) gives and what the objective, the report and the
figures read; they need its fields, not the simulator behind them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.derived.splits import Segment
from fitting.measures.features import States, states_from_pairs
from pedmujoco.humans.params import Population


@dataclass(frozen=True)
class Rollouts:
    """Simulated (or replayed) trajectories, row m = segment ``segment[m]``, repeat ``repeat[m]``."""

    states: States  # (M, T) trajectories, NaN past each row's length
    segment: np.ndarray  # (M,) int, index into ``segments``
    repeat: np.ndarray  # (M,) int
    segments: list[Segment]
    gaze: np.ndarray  # (M, T) rad, relative to the body (0 without acuity)
    veh_target: np.ndarray  # (M, T) m/s^2, the driver's target acceleration
    veh_accel_sim: np.ndarray  # (M, T) m/s^2, the vehicle's actual acceleration
    ped_live: np.ndarray  # (M, T) bool, the pedestrian was simulated (not yet at goal)
    veh_live: np.ndarray  # (M, T) bool
    collided: np.ndarray  # (M,) bool
    seeds: np.ndarray  # (M,) episode seeds (replay: -1)
    population: Population | None
    variant: str
    context_collided: np.ndarray | None = None  # (M,) bool: the vehicle hit a replayed road user
    # (runs with context only; None without)

    @property
    def n(self) -> int:
        return len(self.segment)

    def real_states(self) -> States:
        """The real trajectories, one row per segment."""
        return states_from_pairs(self.segments)
