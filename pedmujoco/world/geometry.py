"""Site geometry and body dimensions, in the crossing frame (docs/design.md "Frame").

Origin = crossing point (centre of the zebra). ``x`` runs along the road, ``y``
across it. The vehicle drives along the lane centre ``y = 0`` from ``+x``
towards ``-x``; the pedestrian crosses towards ``+y``. Every number the scene,
the env and the data readers use lives here, so that a data set's site (its
``meta.json``) can replace the defaults in one place. The agents' body dimensions
(:class:`AgentDims`, with the eye heights of eq. (1)) are pure data too and live here,
so modules that only need a number (zones, the simulator) do not import MuJoCo.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class SiteGeometry:
    """Dimensions of the crossing site, metres, crossing frame."""

    lane_width: float = 3.5
    """W: width of the driving lane, centred on y = 0 (m)."""
    crossing_width: float = 3.0
    """Z: extent of the zebra along x, |x| <= Z/2 (m)."""
    kerb_near_y: float = -1.75
    """y of the kerb the pedestrian starts behind (m); <= -W/2."""
    kerb_far_y: float = 1.75
    """y of the opposite kerb (m); >= +W/2."""
    pavement_width: float = 4.0
    """Width of each pavement beyond its kerb, drawn in the scene (m)."""
    road_length: float = 80.0
    """Length of road drawn in the scene, centred on the crossing (m)."""
    stripe_width: float = 0.5
    """Width of one zebra stripe along y (m); stripes alternate with gaps of the same width."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("kerb_near_y", "kerb_far_y"):
                continue
            if not (v > 0):
                raise ValueError(f"SiteGeometry.{f.name} must be > 0, got {v!r}")
        if self.kerb_near_y > -self.lane_width / 2 + 1e-9:
            raise ValueError(
                f"SiteGeometry.kerb_near_y={self.kerb_near_y} must be <= -lane_width/2="
                f"{-self.lane_width / 2}"
            )
        if self.kerb_far_y < self.lane_width / 2 - 1e-9:
            raise ValueError(
                f"SiteGeometry.kerb_far_y={self.kerb_far_y} must be >= lane_width/2="
                f"{self.lane_width / 2}"
            )

    @property
    def lane_near_y(self) -> float:
        """y of the lane edge on the pedestrian's start side (m)."""
        return -self.lane_width / 2

    @property
    def lane_far_y(self) -> float:
        """y of the far lane edge; the pedestrian's goal is y >= this (m)."""
        return self.lane_width / 2

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "site geometry") -> SiteGeometry:
        """Build from a mapping (e.g. a meta.json ``site`` block); unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
        for k, v in d.items():
            if isinstance(v, bool):  # float(True) == 1.0: a flag is not a length
                raise ValueError(f"{where}: field {k!r} must be a number (m), got {v!r}")
        try:
            return cls(**{k: float(v) for k, v in d.items()})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from e


PED_EYE_HEIGHT = 1.6  # m, pedestrian eye height over the ground (paper, eq. 1)
DRIVER_EYE_HEIGHT = 1.2  # m, driver eye height over the ground (paper, eq. 1)


@dataclass(frozen=True)
class AgentDims:
    """Body dimensions of both agents (docs/design.md "Frame"), metres."""

    ped_radius: float = 0.25
    ped_height: float = 1.7
    ped_eye_height: float = PED_EYE_HEIGHT  # eq. (1) and the eye camera
    veh_length: float = 4.5
    veh_width: float = 1.8
    veh_height: float = 1.5
    driver_eye_height: float = DRIVER_EYE_HEIGHT

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if not (v > 0):
                raise ValueError(f"AgentDims.{name} must be > 0, got {v!r}")
        if self.ped_height < 2 * self.ped_radius:
            raise ValueError("AgentDims.ped_height must be >= 2 * ped_radius")
