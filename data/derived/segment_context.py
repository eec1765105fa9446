"""A data segment's context road users as the simulator replays them (issue 31).

Why in the data layer: training starts episodes from data segments with their context
(``training.runfolder.context_starts``) and fitting and evaluation roll each segment out
with its own (``fitting.evaluation.rollout``); both must cut a pair's context tracks at the
segment's start the same way. A segment's context is its pair's tracks from the segment's
first sample to the pair's last (``ContextTracks.window``), re-based to the segment's start
and put on the control grid by ``pedmujoco.world.context.replay_from_samples``: step ``k``
of the episode is ``k * dt`` after the segment's first sample, and a track vanishes where
its log (or the pair) ends, however long the episode runs on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from data.canonical.load import Pair
from data.derived.splits import Segment
from pedmujoco.world.context import ContextReplay, replay_from_samples

_T_TOL = 1e-6  # s


class NoContextError(ValueError):
    """A run with context was given a data set (or a pair) without context tracks."""


def require_context(data: Any, who: str, where: str) -> None:
    """``data`` (an ``InteractionSet``) carries context tracks (a format v2 set), else
    ``NoContextError`` naming ``who`` (the run and its ``context_k``) and ``where`` (the set)."""
    if not getattr(data, "has_context", False):
        raise NoContextError(f"{where}: has no context tracks (a format v1 set, or loaded with "
                             f"context=False), but {who} observes context pedestrians; give the set "
                             "extracted with --context (format v2, docs/data-format.md)")


def segment_replay(pair: Pair, start: int, dt: float, n_steps: int) -> ContextReplay:
    """The context of ``pair`` from its sample ``start`` on, as a replay of at most ``n_steps``
    grid times (``k * dt``, s); only the samples up to the pair's end exist."""
    if pair.context is None:
        raise NoContextError(f"pair {pair.pair_id}: has no context tracks")
    t0 = float(pair.t[start])
    c = pair.context.window(t0, float(pair.t[-1]))
    n = min(int(n_steps), int(round((float(pair.t[-1]) - t0) / dt + _T_TOL)) + 1)
    return replay_from_samples(c.track_id, c.kind, c.t, c.x, c.y, c.speed, c.heading, dt, max(n, 1))


def segment_contexts(data: Any, segments: Sequence[Segment], dt: float,
                     n_steps: int) -> list[ContextReplay]:
    """Each segment's own context (``segment_replay``), its pair looked up by ``pair_id`` in
    ``data`` (an ``InteractionSet`` or a list of pairs)."""
    pairs = {p.pair_id: p for p in getattr(data, "pairs", data)}
    out = []
    for s in segments:
        if s.pair_id not in pairs:
            raise NoContextError(f"segment of pair {s.pair_id}: the pair is not in the data set given")
        out.append(segment_replay(pairs[s.pair_id], s.start, dt, n_steps))
    return out
