"""A pair's context tracks from its clip: every other road user the reader has for the clip
(the pedestrians who cross, those who do not, the vehicles moving or parked), at the pair's
samples, mapped into the pair's crossing frame.

Why here and not in a reader: the pipeline already holds each clip's tracks and each pair's
frame and window, so one function serves every reader that gives clips (DUT, and a canonical
set given back as clips). A reader without other road users (CQUT-PVI) has none to give.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from data.canonical.context import KINDS, ContextTracks
from data.extraction.tracks import FrameMap, Track


def context_of(others: Sequence[Track], k: np.ndarray, dt: float, fmap: FrameMap) -> ContextTracks:
    """The rows of ``others`` at the pair's time indices ``k`` (its window on the clip's grid,
    ``t = k * dt``), in the frame ``fmap``, sorted by kind and id; ``t`` counts from ``k[0]``.
    A track present at none of them is left out; one that starts or ends inside the window
    has rows only where its log has it."""
    for tr in others:
        if not isinstance(tr.track_id, (int, np.integer)) or isinstance(tr.track_id, bool):
            raise ValueError(f"context: {tr.kind} track {tr.track_id!r}: a context track's id "
                             "must be an integer (docs/data-format.md, context file)")
    parts: list[tuple[Track, np.ndarray]] = []
    for tr in sorted(others, key=lambda tr: (KINDS.index(tr.kind), int(tr.track_id))):
        _, _, b = np.intersect1d(k, tr.k, assume_unique=True, return_indices=True)
        if len(b):
            parts.append((tr, b))
    if not parts:
        return ContextTracks.empty()
    cat = np.concatenate
    x, y = fmap.positions(cat([tr.x[b] for tr, b in parts]), cat([tr.y[b] for tr, b in parts]))
    heading = np.mod(fmap.headings(cat([tr.heading[b] for tr, b in parts])), 2 * np.pi)
    return ContextTracks(
        track_id=cat([np.full(len(b), int(tr.track_id)) for tr, b in parts]),
        kind=cat([np.full(len(b), KINDS.index(tr.kind)) for tr, b in parts]),
        t=np.round(cat([(tr.k[b] - k[0]) * dt for tr, b in parts]), 9),
        x=x, y=y,
        speed=cat([tr.speed[b] for tr, b in parts]),
        heading=heading,
    )
