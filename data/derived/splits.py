"""Split helpers: k folds over pairs (the paper's 3-fold check) and the 2 s segments
that fitting uses, with k folds over those.

Segments of one pair share its pedestrian and vehicle, so ``kfold_segments`` can keep
a pair's segments in one fold (``group_by_pair=True``) to avoid judging a model on
the continuation of a trajectory it was fitted on.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np

from data.canonical.load import STATE_COLUMNS, InteractionSet, Pair
from pedmujoco.world.start_states import StartState

T = TypeVar("T")


class Fold(NamedTuple):
    train: list
    test: list


class Segment(NamedTuple):
    """``n_steps`` steps (``n_steps + 1`` samples) of one pair from ``start``."""

    pair_id: str
    start: int  # index of the first sample in the pair
    dt: float  # s
    t: np.ndarray  # s, time within the pair
    ped_x: np.ndarray
    ped_y: np.ndarray
    ped_speed: np.ndarray
    ped_heading: np.ndarray
    veh_x: np.ndarray
    veh_y: np.ndarray
    veh_speed: np.ndarray
    veh_heading: np.ndarray
    veh_accel: np.ndarray

    @property
    def n_steps(self) -> int:
        return len(self.t) - 1

    def start_state(self) -> StartState:
        return StartState(
            ped_x=float(self.ped_x[0]),
            ped_y=float(self.ped_y[0]),
            ped_speed=float(self.ped_speed[0]),
            ped_heading=float(self.ped_heading[0]),
            veh_x=float(self.veh_x[0]),
            veh_speed=float(self.veh_speed[0]),
            veh_accel=float(self.veh_accel[0]),
        )


def _kfold(items: Sequence[T], k: int, seed: int) -> list[Fold]:
    if not 2 <= k <= len(items):
        raise ValueError(f"k must be in [2, {len(items)}] (number of items), got {k}")
    order = np.random.default_rng(seed).permutation(len(items))
    chunks = np.array_split(order, k)
    folds = []
    for i in range(k):
        test = set(chunks[i].tolist())
        folds.append(
            Fold([items[j] for j in order if j not in test], [items[j] for j in chunks[i]])
        )
    return folds


def kfold_pairs(pairs: Sequence[Pair] | InteractionSet, k: int = 3, seed: int = 0) -> list[Fold]:
    """k folds over pairs: each pair is in exactly one test fold; sizes differ by <= 1."""
    items = list(pairs.pairs if isinstance(pairs, InteractionSet) else pairs)
    return _kfold(items, k, seed)


def segments(
    set_or_pairs: InteractionSet | Iterable[Pair], length_s: float = 2.0
) -> list[Segment]:
    """Consecutive segments of ``length_s`` seconds per pair; neighbours share their
    boundary sample (one segment's end state is the next one's start), so a 6 s pair
    of 61 samples gives three 2 s segments. A shorter tail is dropped."""
    pairs = set_or_pairs.pairs if isinstance(set_or_pairs, InteractionSet) else set_or_pairs
    out: list[Segment] = []
    for p in pairs:
        n = int(round(length_s / p.dt))
        if n < 1:
            raise ValueError(f"length_s {length_s} shorter than dt {p.dt}")
        acc = p.veh_accel
        for s in range(0, len(p) - n, n):
            sl = slice(s, s + n + 1)
            cols = {c: getattr(p, c)[sl] for c in STATE_COLUMNS}
            out.append(Segment(p.pair_id, s, p.dt, p.t[sl], veh_accel=acc[sl], **cols))
    return out


def whole_pairs(set_or_pairs: InteractionSet | Iterable[Pair]) -> list[Segment]:
    """Each pair as one segment from its first to its last sample (what closed-loop
    evaluation reproduces)."""
    pairs = set_or_pairs.pairs if isinstance(set_or_pairs, InteractionSet) else set_or_pairs
    return [Segment(p.pair_id, 0, p.dt, p.t, veh_accel=p.veh_accel,
                    **{c: getattr(p, c) for c in STATE_COLUMNS}) for p in pairs]


def kfold_segments(
    segs: Sequence[Segment], k: int = 3, seed: int = 0, group_by_pair: bool = True
) -> list[Fold]:
    """k folds over segments; with ``group_by_pair`` all segments of a pair share a fold."""
    if not group_by_pair:
        return _kfold(list(segs), k, seed)
    ids = sorted({s.pair_id for s in segs})
    folds = []
    for f in _kfold(ids, k, seed):
        test = set(f.test)
        folds.append(
            Fold([s for s in segs if s.pair_id not in test], [s for s in segs if s.pair_id in test])
        )
    return folds
