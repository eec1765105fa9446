"""A pair's context tracks: the other road users of its clip (pedestrians, vehicles)
over the pair's time span, in the pair's crossing frame (docs/data-format.md "Context").

Why its own type: a crowded clip gives a pair about 60 context tracks of up to 61 samples
each, so the DUT set holds a quarter of a million context samples. They are kept as one
numpy array per column (``ContextTracks``), one row per track and sample, never as Python
objects per row; the loader hands each pair a view of the set-wide arrays, so the context
of a whole set costs one copy of its rows.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

KINDS: tuple[str, ...] = ("ped", "veh")
"""The kinds of road user; ``ContextTracks.kind`` holds the index into this tuple."""
KIND_PED, KIND_VEH = 0, 1
CONTEXT_VALUE_COLUMNS: tuple[str, ...] = ("t", "x", "y", "speed", "heading")
CONTEXT_COLUMNS: tuple[str, ...] = ("pair_id", "track_id", "kind", *CONTEXT_VALUE_COLUMNS)
_T_TOL = 1e-6  # s: the writer rounds times to 1e-6 s


class ContextTrack(NamedTuple):
    """Where one track's rows sit in a ``ContextTracks`` (for iterating, not storage)."""

    kind: str  # "ped" or "veh"
    track_id: int
    rows: slice


@dataclass(frozen=True, eq=False)
class ContextTracks:
    """The context of one pair: one row per track and sample, a track's rows contiguous
    with ``t`` increasing. A track is named by ``(kind, track_id)``: DUT numbers its
    pedestrians and its vehicles separately, so a pedestrian and a vehicle may share an id.
    A track appears only at the samples where its log has it (it vanishes where it ends)."""

    track_id: np.ndarray  # int64, the id in the original data
    kind: np.ndarray  # int8, index into KINDS
    t: np.ndarray  # s since the pair's start, on the pair's time grid
    x: np.ndarray  # m, crossing frame
    y: np.ndarray  # m, crossing frame
    speed: np.ndarray  # m/s, magnitude
    heading: np.ndarray  # rad, math convention (from +x, counter-clockwise) in [0, 2 pi)

    def __post_init__(self) -> None:
        n = len(self.t)
        for name, dtype in (("track_id", np.int64), ("kind", np.int8), ("t", float), ("x", float),
                            ("y", float), ("speed", float), ("heading", float)):
            a = np.asarray(getattr(self, name), dtype=dtype)  # no copy when it already is
            if a.shape != (n,):
                raise ValueError(f"context: {name} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, name, a)
        if n and (self.kind.min() < 0 or self.kind.max() >= len(KINDS)):
            raise ValueError(f"context: kind codes must index {KINDS}")

    @classmethod
    def empty(cls) -> ContextTracks:
        """No other road user (a clip where the pair is alone)."""
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int8), z, z, z, z, z)

    def __len__(self) -> int:
        return len(self.t)

    def _starts(self) -> np.ndarray:
        """Row index where each track begins."""
        if not len(self):
            return np.zeros(0, dtype=np.intp)
        new = (np.diff(self.track_id) != 0) | (np.diff(self.kind) != 0)
        return np.r_[0, np.flatnonzero(new) + 1]

    @property
    def n_tracks(self) -> int:
        return len(self._starts())

    def tracks(self) -> Iterator[ContextTrack]:
        """Each track's kind, id and rows, in storage order."""
        starts = self._starts()
        ends = np.r_[starts[1:], len(self)] if len(starts) else starts  # none: no track at all
        for a, b in zip(starts, ends, strict=True):
            yield ContextTrack(KINDS[int(self.kind[a])], int(self.track_id[a]), slice(int(a), int(b)))

    def rows(self, keep: np.ndarray | slice) -> ContextTracks:
        """The rows ``keep`` (a boolean mask or a slice; a slice gives views, no copy)."""
        return ContextTracks(self.track_id[keep], self.kind[keep], self.t[keep], self.x[keep],
                             self.y[keep], self.speed[keep], self.heading[keep])

    def of_kind(self, kind: str) -> ContextTracks:
        """Only the pedestrians (``"ped"``) or only the vehicles (``"veh"``)."""
        return self.rows(self.kind == KINDS.index(kind))

    def window(self, t_start: float, t_stop: float) -> ContextTracks:
        """Rows with ``t_start <= t <= t_stop`` (s), time re-based to ``t_start``: the
        context of a pair sliced to those samples (``Pair.slice``)."""
        out = self.rows((self.t >= t_start - _T_TOL) & (self.t <= t_stop + _T_TOL))
        object.__setattr__(out, "t", np.round(out.t - t_start, 9))
        return out

    def check_span(self, duration: float, where: str) -> None:
        """The context lies inside its pair's time span ``[0, duration]`` (s)."""
        if len(self) and (self.t.min() < -_T_TOL or self.t.max() > duration + _T_TOL):
            raise ValueError(f"{where}: context times {self.t.min():.6f}..{self.t.max():.6f} s "
                             f"outside the pair's span 0..{duration:.6f} s")
