"""The canonical interaction format's definition: its name and version, columns,
value ranges and frame note, and the in-memory types ``Pair`` and ``InteractionSet``.

The loader (``data.canonical.load``), its checks (``data.canonical.checks``) and the writer
(``data.canonical.write``) all build on this module; it imports none of them.
See ``docs/data-format.md`` for the specification.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from data.canonical.context import ContextTracks
from pedmujoco.world.geometry import SiteGeometry
from pedmujoco.world.start_states import StartState

FORMAT_NAME = "pedmujoco-interactions"
FORMAT_VERSION = 1
"""The version of a set without context: written exactly as before context existed."""
CONTEXT_FORMAT_VERSION = 2
"""The version of a set with context tracks (``<name>.context.csv`` beside the CSV)."""
FORMAT_VERSIONS = (FORMAT_VERSION, CONTEXT_FORMAT_VERSION)

STATE_COLUMNS: tuple[str, ...] = (
    "ped_x",
    "ped_y",
    "ped_speed",
    "ped_heading",
    "veh_x",
    "veh_y",
    "veh_speed",
    "veh_heading",
)
COLUMNS: tuple[str, ...] = ("pair_id", "t", *STATE_COLUMNS)
SPEED_COLUMNS = ("ped_speed", "veh_speed")
MAX_SPEED = 60.0  # m/s; anything faster is a unit error (km/h, px/frame), not a road user
REQUIRED_PAIR_META = (
    "clip",
    "ped_track_id",
    "veh_track_id",
    "time_offset_s",
    "n_others_within_10m",
)
PAIR_ID_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
FRAME_NOTE = (
    "crossing frame (docs/design.md \"Frame\"): origin at the crossing point, x along the road, vehicle "
    "lane centre at y=0, vehicle drives from +x towards -x, pedestrian crosses towards +y. "
    "ped_heading: rad from +y, positive towards +x. veh_heading: rad, math convention "
    "(from +x, counter-clockwise) wrapped to [0, 2*pi), so straight approach = pi."
)


class DataFormatError(ValueError):
    """A canonical file (or a raw file a reader converts) breaks the format; the
    message names the file, the row (1-based line number, header = 1) and the column."""


@dataclass(frozen=True, eq=False)
class Pair:
    """One pedestrian-vehicle interaction, sampled every ``dt`` seconds, crossing frame.

    ``t`` is time since the pair's start (s); ``meta["time_offset_s"]`` places it in
    the original clip. Arrays all have the same length. ``context`` holds the other road
    users of the pair's clip over its time span (``data.canonical.context``), or None when
    the set carries no context (a v1 set, CQUT-PVI).
    """

    pair_id: str
    source: str
    dt: float  # s
    site: SiteGeometry
    t: np.ndarray  # s
    ped_x: np.ndarray  # m
    ped_y: np.ndarray  # m
    ped_speed: np.ndarray  # m/s
    ped_heading: np.ndarray  # rad, from +y, positive towards +x
    veh_x: np.ndarray  # m, vehicle centre
    veh_y: np.ndarray  # m, lateral offset from the lane centre
    veh_speed: np.ndarray  # m/s, magnitude
    veh_heading: np.ndarray  # rad, math convention in [0, 2 pi); pi = towards -x
    meta: dict[str, Any] = field(default_factory=dict)
    context: ContextTracks | None = None

    def __post_init__(self) -> None:
        n = len(self.t)
        for c in ("t", *STATE_COLUMNS):
            a = np.asarray(getattr(self, c), dtype=float)
            if a.shape != (n,):
                raise ValueError(f"pair {self.pair_id}: {c} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, c, a)
        if self.context is not None:
            self.context.check_span(self.duration, f"pair {self.pair_id}")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def veh_accel(self) -> np.ndarray:
        """Vehicle acceleration along its direction of travel (m/s^2), central speed
        differences (one-sided at the ends). The evaluator starts rollouts with it, so
        that a braking vehicle in the data is not restarted at constant speed."""
        if len(self.veh_speed) < 2:
            return np.zeros_like(self.veh_speed)
        return np.gradient(self.veh_speed, self.dt)

    def start_state(self, index: int = 0) -> StartState:
        """The true state at sample ``index`` as the simulator's start state."""
        return StartState(
            ped_x=float(self.ped_x[index]),
            ped_y=float(self.ped_y[index]),
            ped_speed=float(self.ped_speed[index]),
            ped_heading=float(self.ped_heading[index]),
            veh_x=float(self.veh_x[index]),
            veh_speed=float(self.veh_speed[index]),
            veh_accel=float(self.veh_accel[index]),
        )

    def slice(self, start: int, stop: int, pair_id: str | None = None) -> Pair:
        """Samples ``start:stop`` with time re-based to 0 and the offset moved into meta;
        the context keeps the rows of those samples."""
        meta = dict(self.meta)
        meta["time_offset_s"] = float(meta.get("time_offset_s", 0.0)) + float(
            self.t[start] - self.t[0]
        )
        cols = {c: getattr(self, c)[start:stop] for c in STATE_COLUMNS}
        t = np.round(np.arange(stop - start) * self.dt, 9)
        context = None
        if self.context is not None:
            kept = self.t[start:stop]
            context = (self.context.window(float(kept[0]), float(kept[-1])) if len(kept)
                       else ContextTracks.empty())
        return Pair(pair_id or self.pair_id, self.source, self.dt, self.site, t, meta=meta,
                    context=context, **cols)


@dataclass(frozen=True, eq=False)
class InteractionSet:
    """All pairs of one data set, with the set-level site (the one simulators use)."""

    source: str
    dt: float  # s
    site: SiteGeometry
    pairs: list[Pair]
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form provenance (e.g. extraction settings and stage counts), kept verbatim."""

    def __len__(self) -> int:
        return len(self.pairs)

    @property
    def has_context(self) -> bool:
        """The pairs carry context tracks (a v2 set); then every pair has one, maybe empty."""
        return any(p.context is not None for p in self.pairs)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.pairs)

    def by_id(self, pair_id: str) -> Pair:
        for p in self.pairs:
            if p.pair_id == pair_id:
                return p
        raise KeyError(f"no pair {pair_id!r}; known: {[p.pair_id for p in self.pairs][:10]}...")


def _beside(csv_path: str | os.PathLike[str], suffix: str) -> Path:
    """``foo.csv`` -> ``foo<suffix>`` in the same folder."""
    p = Path(csv_path)
    stem = p.name[:-4] if p.name.endswith(".csv") else p.name
    return p.with_name(stem + suffix)


def meta_path(csv_path: str | os.PathLike[str]) -> Path:
    """``foo.csv`` -> ``foo.meta.json`` (beside it)."""
    return _beside(csv_path, ".meta.json")


def context_path(csv_path: str | os.PathLike[str]) -> Path:
    """``foo.csv`` -> ``foo.context.csv`` (beside it): where a v2 set's context lies."""
    return _beside(csv_path, ".context.csv")


def make_set(
    pairs: Sequence[Pair],
    source: str,
    dt: float,
    site: SiteGeometry | None = None,
    extra: Mapping[str, Any] | None = None,
) -> InteractionSet:
    """Build a set; the set-level site defaults to the most common pair site, so the
    simulator uses the geometry most pairs share."""
    if site is None:
        if not pairs:
            site = SiteGeometry()
        else:
            counts: dict[SiteGeometry, int] = {}
            for p in pairs:
                counts[p.site] = counts.get(p.site, 0) + 1
            site = max(counts, key=lambda g: counts[g])
    return InteractionSet(source, dt, site, list(pairs), dict(extra or {}))
