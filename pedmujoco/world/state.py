"""The state of N episodes' agents as named records of (N,) arrays: ``PedState``, ``VehState``.

Why records: the simulator's state was a dozen loose arrays on ``BatchSim`` and the event
and termination functions (``pedmujoco.task.outcome``) took them one by one, ten and
eleven positional arrays in an order only the signature knew. A record groups the arrays
that belong to one agent (the ``ped_`` / ``veh_`` prefix rule of docs/architecture.md, the
prefix dropped inside the record): ``sim.ped.x`` is the pedestrian's x, ``sim.veh.speed``
the vehicle's speed. The records only hold references: the simulator rebinds or mutates
their arrays exactly as it did the loose ones, so the step allocates nothing more.
``BatchSim.state_dict`` keeps its flat keys (``ped_x``, ``veh_speed``, ...), so checkpoints
written before the records load unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(eq=False, slots=True)
class PedState:
    """The pedestrians of N episodes, (N,) each."""

    x: np.ndarray  # m, crossing frame (pedmujoco.world.geometry): x along the road
    y: np.ndarray  # m, across the road (the pedestrian crosses towards +y)
    heading: np.ndarray  # rad, 0 along +y
    gaze: np.ndarray  # rad, relative to the heading
    done: np.ndarray  # bool latch: the pedestrian has left (goal)

    @classmethod
    def zeros(cls, n: int) -> PedState:
        z = np.zeros
        return cls(z(n), z(n), z(n), z(n), np.zeros(n, dtype=bool))


@dataclass(eq=False, slots=True)
class VehState:
    """The vehicles of N episodes, (N,) each."""

    x: np.ndarray  # m, along the road (the vehicle drives towards -x)
    y: np.ndarray  # m, across the road (the lane centre, 0)
    speed: np.ndarray  # m/s, >= 0 when approaching
    accel: np.ndarray  # m/s^2, the acceleration after the driver's low-pass
    target: np.ndarray  # m/s^2, the commanded acceleration
    done: np.ndarray  # bool latch: the vehicle has left (goal)
    in_zone: np.ndarray  # bool latch: the vehicle is in the non-yield zone
    nonyield_given: np.ndarray  # bool latch: the non-yield penalty has been given this episode

    @classmethod
    def zeros(cls, n: int) -> VehState:
        z, b = np.zeros, (lambda k: np.zeros(k, dtype=bool))
        return cls(z(n), z(n), z(n), z(n), z(n), b(n), b(n), b(n))


class Live(NamedTuple):
    """Which episodes a step moves, (N,) bool each: the episode, and each agent in it."""

    episode: np.ndarray  # the episode has not ended
    ped: np.ndarray  # ... and its pedestrian has not left
    veh: np.ndarray  # ... and its vehicle has not left
