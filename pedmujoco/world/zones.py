"""Named predicates on the state: goals, off-crossing, the non-yield zone.

Each is a vectorised function of positions (m) and the site geometry, so the
reward, termination and metrics code say *what* they test, and tests can check
the numbers directly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pedmujoco.world.geometry import AgentDims, SiteGeometry

NONYIELD_ZONE = 5.0  # m, extent of the zone before the zebra (paper, "Vehicle agent")
NEAR_CROSSING_X = 2.0  # m, pedestrian within this of the zebra along x
NEAR_KERB_Y = 3.0  # m, pedestrian within this of the kerb along y


def ped_at_goal(ped_y: npt.ArrayLike, g: SiteGeometry) -> np.ndarray:
    """The pedestrian has crossed the driving lane: y >= W/2."""
    return np.asarray(ped_y) >= g.lane_far_y


def veh_at_goal(veh_x: npt.ArrayLike, g: SiteGeometry, dims: AgentDims) -> np.ndarray:
    """The vehicle's rear has passed the zebra: x_centre <= -Z/2 - L/2."""
    return np.asarray(veh_x) <= -g.crossing_width / 2 - dims.veh_length / 2


def ped_on_road_off_crossing(ped_x: npt.ArrayLike, ped_y: npt.ArrayLike, g: SiteGeometry) -> np.ndarray:
    """Pedestrian on the carriageway (between the kerbs) but outside the zebra (|x| > Z/2)."""
    y = np.asarray(ped_y)
    return (y > g.kerb_near_y) & (y < g.kerb_far_y) & (np.abs(np.asarray(ped_x)) > g.crossing_width / 2)


def veh_in_nonyield_zone(
    veh_x: npt.ArrayLike, g: SiteGeometry, dims: AgentDims, zone: float = NONYIELD_ZONE
) -> np.ndarray:
    """Vehicle body overlaps the zone from ``zone`` m before the zebra to its far edge."""
    x = np.asarray(veh_x)
    front = x - dims.veh_length / 2
    rear = x + dims.veh_length / 2
    return (front <= g.crossing_width / 2 + zone) & (rear >= -g.crossing_width / 2)


def ped_near_crossing(
    ped_x: npt.ArrayLike,
    ped_y: npt.ArrayLike,
    g: SiteGeometry,
    dx: float = NEAR_CROSSING_X,
    dy: float = NEAR_KERB_Y,
) -> np.ndarray:
    """Pedestrian within ``dx`` m of the zebra in x and within ``dy`` m of the near kerb
    in y, and not yet across the lane: a pedestrian the driver must yield to."""
    x, y = np.asarray(ped_x), np.asarray(ped_y)
    return (
        (np.abs(x) <= g.crossing_width / 2 + dx)
        & (y >= g.kerb_near_y - dy)
        & (y < g.lane_far_y)
    )


def ahead_in_lane(x: npt.ArrayLike, y: npt.ArrayLike, veh_x: npt.ArrayLike, g: SiteGeometry,
                  dims: AgentDims) -> np.ndarray:
    """A pedestrian at (x, y) m is ahead of the vehicle's front bumper (``x < veh_x - L/2``) and
    its body overlaps the driving lane (``lane_near_y - r <= y <= lane_far_y + r``): a context
    pedestrian the driver lists (docs/environment.md "Context road users")."""
    x, y = np.asarray(x), np.asarray(y)
    r = dims.ped_radius
    front = np.asarray(veh_x) - dims.veh_length / 2
    return (x < front) & (y >= g.lane_near_y - r) & (y <= g.lane_far_y + r)
