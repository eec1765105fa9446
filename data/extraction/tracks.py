"""Tracks of road users in a clip, and the map from a site's frame into the crossing frame.

Why its own module: the readers (``data.readers.dut``, other sources) produce these and the
extraction pipeline (``data.extract``) consumes them; neither should import the other
for a data type. The crossing frame is docs/design.md "Frame".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from pedmujoco.world.geometry import SiteGeometry


class Track(NamedTuple):
    """One road user's track on a clip-wide time grid ``t = k * dt`` (site frame)."""

    kind: str  # "ped" or "veh"
    track_id: int | str
    k: np.ndarray  # integer time index; t = k * dt (s)
    x: np.ndarray  # m
    y: np.ndarray  # m
    speed: np.ndarray  # m/s, >= 0
    heading: np.ndarray  # rad, math convention in the site frame


@dataclass(frozen=True)
class FrameMap:
    """Site frame -> crossing frame: ``p_f = A (p - origin)``, A orthonormal (det +-1)."""

    origin: tuple[float, float]
    A: tuple[tuple[float, float], tuple[float, float]]

    def positions(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.A
        dx, dy = x - self.origin[0], y - self.origin[1]
        return a[0][0] * dx + a[0][1] * dy, a[1][0] * dx + a[1][1] * dy

    def headings(self, h: np.ndarray) -> np.ndarray:
        """Math-convention heading in the crossing frame."""
        a = self.A
        c, s = np.cos(h), np.sin(h)
        return np.arctan2(a[1][0] * c + a[1][1] * s, a[0][0] * c + a[0][1] * s)

    @property
    def reflected(self) -> bool:
        a = self.A
        return a[0][0] * a[1][1] - a[0][1] * a[1][0] < 0


IDENTITY = FrameMap((0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)))

FrameFor = Callable[[Track, Track], "tuple[FrameMap, SiteGeometry, dict[str, Any]] | None"]


@dataclass
class Clip:
    """Tracks of one recording. ``frame_for(veh, ped)`` returns the crossing frame of
    that pair, its site and extra metadata, or None when the two cannot form a pair
    (e.g. the vehicle never drives through the crossing)."""

    clip: str
    source: str
    dt: float  # s
    peds: list[Track]
    vehs: list[Track]
    frame_for: FrameFor
    others: list[Track] = field(default_factory=list)
    """Road users that cannot be paired but count as 'others within 10 m'."""
