"""Start states of an episode, and the embedded generator used when no data set is given.

A start-state source is any object with ``sample(rng) -> StartState``; the data
package's KDE is one, :class:`EmbeddedStartSampler` (docs/design.md "Frame") the default.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import NamedTuple, Protocol

import numpy as np

from pedmujoco.world.extent import PHYSICAL_LIMITS, ScenarioExtent
from pedmujoco.world.geometry import SiteGeometry


def heading_towards_crossing(ped_x: float, ped_y: float) -> float:
    """Walking heading (rad, from +y, positive towards +x) that points a pedestrian at
    (ped_x, ped_y) on the near side at the crossing point; straight across at y -> 0."""
    return float(np.arctan2(-ped_x, max(-ped_y, 1e-6)))


class StartState(NamedTuple):
    """Initial true state of both agents, crossing frame, SI units."""

    ped_x: float  # m
    ped_y: float  # m
    ped_speed: float  # m/s
    ped_heading: float  # rad, from +y, positive towards +x
    veh_x: float  # m, vehicle centre
    veh_speed: float  # m/s, towards -x
    veh_accel: float = 0.0  # m/s^2, signed along the vehicle's direction of travel


class StartSampler(Protocol):
    def sample(self, rng: np.random.Generator) -> StartState: ...


class EmbeddedStartSampler:
    """docs/design.md "Frame": vehicle 10-30 m upstream at 4-13 m/s (the extent's
    ``approach_min..approach_length`` and ``veh_speed_min..veh_speed_max``, unless given);
    pedestrian 0-10 m from the crossing along x on either side, 0-5 m behind the near kerb,
    0.8-1.8 m/s, heading towards the crossing."""

    def __init__(
        self,
        geometry: SiteGeometry | None = None,
        veh_x_range: tuple[float, float] | None = None,  # m; None: from the extent
        veh_speed_range: tuple[float, float] | None = None,  # m/s; None: from the extent
        ped_dx_range: tuple[float, float] = (0.0, 10.0),  # m, |x| from crossing point
        ped_behind_kerb_range: tuple[float, float] = (0.0, 5.0),  # m
        ped_speed_range: tuple[float, float] = (0.8, 1.8),  # m/s
        extent: ScenarioExtent | None = None,
    ) -> None:
        self.geometry = geometry or SiteGeometry()
        e = extent or ScenarioExtent()
        self.veh_x_range = veh_x_range or (e.approach_min, e.approach_length)
        self.veh_speed_range = veh_speed_range or (e.veh_speed_min, e.veh_speed_max)
        self.ped_dx_range = ped_dx_range
        self.ped_behind_kerb_range = ped_behind_kerb_range
        self.ped_speed_range = ped_speed_range

    def sample(self, rng: np.random.Generator) -> StartState:
        g = self.geometry
        side = 1.0 if rng.random() < 0.5 else -1.0
        ped_x = side * rng.uniform(*self.ped_dx_range)
        ped_y = g.kerb_near_y - rng.uniform(*self.ped_behind_kerb_range)
        heading = heading_towards_crossing(ped_x, ped_y)
        return StartState(
            ped_x=float(ped_x),
            ped_y=float(ped_y),
            ped_speed=float(rng.uniform(*self.ped_speed_range)),
            ped_heading=heading,
            veh_x=float(rng.uniform(*self.veh_x_range)),
            veh_speed=float(rng.uniform(*self.veh_speed_range)),
        )


def as_start_state(obj: object) -> StartState:
    """A StartState from a StartState, a mapping of its fields or a sequence in field
    order; anything else is a ValueError naming the option."""
    if isinstance(obj, StartState):
        return obj
    try:
        if isinstance(obj, Mapping):
            return StartState(**obj)
        if isinstance(obj, (str, bytes)) or not isinstance(obj, Iterable):
            raise TypeError(f"got {type(obj).__name__}")
        return StartState(*obj)
    except TypeError as e:
        raise ValueError(f"reset option 'start_state' must be a StartState (fields "
                         f"{', '.join(StartState._fields)}): {e}") from None


START_LIMITS: dict[str, tuple[float, float]] = PHYSICAL_LIMITS
"""Plausibility limits of a start state (field -> (low, high), SI): the one table the
extent's upper bounds come from too (``pedmujoco.world.extent.PHYSICAL_LIMITS``, why each)."""


def check_start_state(s: StartState,
                      limits: Mapping[str, tuple[float, float]] = START_LIMITS) -> StartState:
    """Every field a finite real number inside ``limits`` (field -> (low, high), SI);
    fields without limits need only be finite. Raises ValueError naming the field.

    Why: a NaN start gives a whole episode of NaN observations and rewards, a state
    1e9 m away is a unit slip or garbage (the agents could not perceive it: their
    normalised observation saturates) and a negative speed one the model has no
    meaning for, so all are refused at reset. Headings need only be finite."""
    for name, v in s._asdict().items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"start_state.{name} must be a number, got {v!r}")
        if not math.isfinite(v):
            raise ValueError(f"start_state.{name} is {v}: must be finite")
        if name in limits:
            lo, hi = limits[name]
            if not lo <= v <= hi:
                raise ValueError(f"start_state.{name} = {v} outside [{lo}, {hi}] "
                                 "(START_LIMITS, SI units)")
    return s
