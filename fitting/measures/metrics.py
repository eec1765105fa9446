"""Realism scores: per-feature KDE NLL, composite NLL, KS, ADE/FDE and the Waymo-style
reverse view (paper, "Fitting of non-policy parameters" and Results).

Two directions of likelihood, both per feature, both averaged over segments (and a
bounded forward one, ``feature_nll(..., bounded=True)``: the density floored a few
bandwidths past the real data's extremes):

- forward (the paper's NLL): a Gaussian KDE with Scott's bandwidth is fitted to the
  real data once; the model's samples are scored under it. Low = the model stays
  where real behaviour is dense. A model that collapses onto the mode scores well.
- reverse (Waymo Open Sim Agents, Montali et al. 2023): for each segment, the model's
  samples (all rollouts, all steps: "independent time steps") form a histogram over a
  fixed range with an additive pseudocount; the real values are scored under it and
  ``exp(mean log p)`` is the likelihood in [0, 1]. Low NLL = the model covers what
  the human did in *that* situation. Collapse is punished here.

The real data's KDE of each feature is ``fitting.measures.feature_kde`` (its grid cache and
tails); who crossed first and the outcome shares are ``fitting.measures.outcomes``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.stats import ks_2samp

from fitting.measures.feature_kde import FeatureKDE
from fitting.measures.features import FEATURES, States

# Waymo-style histogram (reverse view)
HIST_BINS = 20
HIST_PSEUDOCOUNT = 0.1  # added to every bin's count before normalising
HIST_MARGIN = 0.1  # range = real [min, max] widened by this fraction of its span per side


@dataclass
class RealReference:
    """Everything fitted once on the real data: one KDE and one histogram range per feature."""

    kdes: dict[str, FeatureKDE]
    ranges: dict[str, tuple[float, float]]
    real_values: dict[str, np.ndarray] = field(repr=False)  # pooled finite real values

    @classmethod
    def fit(cls, real_features: Mapping[str, np.ndarray], features: Sequence[str] = FEATURES
            ) -> RealReference:
        kdes, ranges, vals = {}, {}, {}
        for f in features:
            x = np.asarray(real_features[f], dtype=float).ravel()
            x = x[np.isfinite(x)]
            kdes[f] = FeatureKDE(x, f)
            lo, hi = float(x.min()), float(x.max())
            pad = HIST_MARGIN * (hi - lo) if hi > lo else 1.0
            ranges[f] = (lo - pad, hi + pad)
            vals[f] = x
        return cls(kdes, ranges, vals)

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(self.kdes)


def _by_group(values: np.ndarray, group: np.ndarray, n_groups: int) -> list[np.ndarray]:
    """Finite values of each group's rows (values (M, T), group (M,))."""
    out = []
    for g in range(n_groups):
        v = values[group == g].ravel()
        out.append(v[np.isfinite(v)])
    return out


def _contiguous_groups(segment: np.ndarray, n_groups: int) -> np.ndarray | None:
    """Row bounds (n_groups + 1,) when ``segment`` is sorted (the rollout's layout), else None.

    Why: slicing a sorted group's rows picks the same values in the same order as the
    boolean mask ``segment == g``, so the means are identical, without n_groups passes
    over all rows (a third of the objective's scoring time on the 89 DUT pairs)."""
    if segment.ndim != 1 or (len(segment) > 1 and np.any(np.diff(segment) < 0)):
        return None
    return np.searchsorted(segment, np.arange(n_groups + 1), side="left")


def feature_nll(ref: RealReference, model_features: Mapping[str, np.ndarray], segment: np.ndarray,
                n_segments: int, bounded: bool = False) -> dict[str, float]:
    """Per feature: mean over segments of the mean -log KDE_real(model sample), nats.

    ``bounded``: the density floored ``BOUNDED_FLOOR_BW`` bandwidths past the real data's
    extremes (``FeatureKDE.bounded_logpdf``), so no single sample or feature can decide the
    composite. Segments with no finite value of a feature (e.g. an undefined PET) are skipped."""
    out = {}
    rows = _contiguous_groups(np.asarray(segment), n_segments)
    for f in ref.features:
        vals = np.asarray(model_features[f], dtype=float)
        finite = np.isfinite(vals)
        nll = np.where(finite, 0.0, np.nan)
        kde = ref.kdes[f]
        nll[finite] = -(kde.bounded_logpdf(vals[finite]) if bounded else kde.logpdf(vals[finite]))
        per_seg = []
        for g in range(n_segments):
            v = nll[segment == g] if rows is None else nll[rows[g]:rows[g + 1]]
            v = v[np.isfinite(v)]
            if len(v):
                per_seg.append(v.mean())
        out[f] = float(np.mean(per_seg)) if per_seg else float("nan")
    return out


def composite(per_feature: Mapping[str, float]) -> float:
    """Mean over features (all weights one, as in the paper)."""
    return float(np.mean([v for v in per_feature.values()]))


def ks_statistics(ref: RealReference, model_features: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Two-sample KS statistic (scipy) of pooled model vs pooled real values per feature."""
    out = {}
    for f in ref.features:
        m = np.asarray(model_features[f], dtype=float).ravel()
        m = m[np.isfinite(m)]
        out[f] = float(ks_2samp(ref.real_values[f], m).statistic) if len(m) else float("nan")
    return out


def reverse_nll(ref: RealReference, model_features: Mapping[str, np.ndarray],
                real_features: Mapping[str, np.ndarray], segment: np.ndarray,
                n_segments: int) -> dict[str, float]:
    """Waymo-style view: per feature, mean over segments of -mean log p(real value) under
    the histogram of that segment's model samples (``HIST_BINS`` bins over the real
    data's widened range, values outside clipped to the edge bins, ``HIST_PSEUDOCOUNT``
    added per bin). Probabilities are bin masses, so the score is bounded below by 0."""
    out = {}
    for f in ref.features:
        lo, hi = ref.ranges[f]
        edges = np.linspace(lo, hi, HIST_BINS + 1)
        sims = _by_group(np.asarray(model_features[f], dtype=float), segment, n_segments)
        reals = np.asarray(real_features[f], dtype=float)
        per_seg = []
        for g in range(n_segments):
            r = reals[g][np.isfinite(reals[g])]
            if not len(r):
                continue
            counts, _ = np.histogram(np.clip(sims[g], lo, hi), bins=edges)
            p = (counts + HIST_PSEUDOCOUNT) / (counts.sum() + HIST_PSEUDOCOUNT * HIST_BINS)
            b = np.clip(np.searchsorted(edges, np.clip(r, lo, hi), side="right") - 1, 0, HIST_BINS - 1)
            per_seg.append(-np.log(p[b]).mean())
        out[f] = float(np.mean(per_seg)) if per_seg else float("nan")
    return out


class Displacement(NamedTuple):
    ade_ped: float  # m
    ade_veh: float  # m
    ade: float  # m, mean of the two agents
    fde_ped: float
    fde_veh: float
    fde: float


def displacement_errors(model: States, real: States, segment: np.ndarray) -> Displacement:
    """ADE (mean over samples 1..L-1) and FDE (sample L-1) against the real segment,
    averaged over rollouts. Pedestrian: Euclidean in (x, y). Vehicle: along the road
    only (|dx|), because the simulated vehicle is held on the lane centre and the data's
    lateral offset is a property of the frame mapping, not of the driver's behaviour.
    Combined = mean of the two agents' errors."""
    rs = real.take(segment)
    if rs.shape != model.shape or np.any(rs.length != model.length):
        raise ValueError("displacement_errors: model and real trajectories differ in shape or length")
    d_ped = np.hypot(model.ped_x - rs.ped_x, model.ped_y - rs.ped_y)
    d_veh = np.abs(model.veh_x - rs.veh_x)
    m, t = model.shape
    steps = (np.arange(t)[None, :] >= 1) & model.valid()
    last = model.length - 1
    rows = np.arange(m)

    def ade(d: np.ndarray) -> float:
        return float(np.mean(np.where(steps, d, 0.0).sum(1) / np.maximum(steps.sum(1), 1)))

    a_p, a_v = ade(d_ped), ade(d_veh)
    f_p, f_v = float(d_ped[rows, last].mean()), float(d_veh[rows, last].mean())
    return Displacement(a_p, a_v, 0.5 * (a_p + a_v), f_p, f_v, 0.5 * (f_p + f_v))

