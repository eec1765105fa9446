"""Start states of an episode, and the embedded generator used when no data set is given.

A start-state source is any object with ``sample(rng) -> StartState``; the data
package's KDE is one, :class:`EmbeddedStartSampler` (docs/design.md "Frame") the default.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from pedmujoco.geometry import SiteGeometry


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
    """docs/design.md "Frame": vehicle 10-30 m upstream at 4-13 m/s; pedestrian 0-10 m
    from the crossing along x on either side, 0-5 m behind the near kerb, 0.8-1.8 m/s,
    heading towards the crossing."""

    def __init__(
        self,
        geometry: SiteGeometry | None = None,
        veh_x_range: tuple[float, float] = (10.0, 30.0),  # m
        veh_speed_range: tuple[float, float] = (4.0, 13.0),  # m/s
        ped_dx_range: tuple[float, float] = (0.0, 10.0),  # m, |x| from crossing point
        ped_behind_kerb_range: tuple[float, float] = (0.0, 5.0),  # m
        ped_speed_range: tuple[float, float] = (0.8, 1.8),  # m/s
    ) -> None:
        self.geometry = geometry or SiteGeometry()
        self.veh_x_range = veh_x_range
        self.veh_speed_range = veh_speed_range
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
