"""Realism scores: per-feature KDE NLL, composite NLL, KS, ADE/FDE, outcome shares and
the Waymo-style reverse view (paper, "Fitting of non-policy parameters" and Results).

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

The KDE is evaluated through a fine grid cache of ``gaussian_kde.logpdf`` (linear
interpolation, exact ``logpdf`` outside the grid), because fitting calls it on
hundreds of thousands of samples per objective; a test checks it against the exact
KDE.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.stats import gaussian_kde, ks_2samp

from fitting.measures.features import FEATURES, States, projected_pet

# Kernel density: grid cache and degenerate-data fallback
_GRID_STEP_BW = 0.02  # grid spacing in bandwidths: log-density interpolation error <~ 1e-4 nats
_GRID_POINTS = (256, 20000)  # bounds on the number of grid points
_GRID_PAD_BW = 8.0  # bandwidths beyond the data's extremes covered by the grid
_TAIL_BW = 6.0  # data within this many bandwidths of an extreme carry the tail beyond the grid
_TAIL_EXP = 40.0  # beyond the grid, kernels smaller than the extreme's by exp(-this) are left out
MIN_BANDWIDTH = 1e-3  # in the feature's unit; used only when the real data is constant
BOUNDED_FLOOR_BW = 3.0  # bounded NLL: the density is floored at its value this many bandwidths
# past the real data's extremes (the lower of the two sides), docs/fitting.md "Bounded NLL"

# Waymo-style histogram (reverse view)
HIST_BINS = 20
HIST_PSEUDOCOUNT = 0.1  # added to every bin's count before normalising
HIST_MARGIN = 0.1  # range = real [min, max] widened by this fraction of its span per side

# Outcome classification (see classify_outcomes)
YIELD_SPEED_FRACTION = 0.75  # vehicle yields if its speed fell to <= this x its start speed ...
YIELD_SPEED_MIN = 0.5  # m/s ... or to <= this, before the pedestrian crossed
OUTCOMES = ("vehicle_first", "ped_first_yield", "ped_first_no_yield", "undecided")


class FeatureKDE:
    """1-D Gaussian KDE (Scott's rule) of one feature's real values, with a log-pdf grid."""

    def __init__(self, values: np.ndarray, name: str = "feature") -> None:
        x = np.asarray(values, dtype=float).ravel()
        x = x[np.isfinite(x)]
        if len(x) < 2:
            raise ValueError(f"feature {name!r}: need >= 2 finite real values for a KDE, got {len(x)}")
        self.name = name
        self.n = len(x)
        self._kde: gaussian_kde | None = None
        if np.ptp(x) > 0:
            self._kde = gaussian_kde(x, bw_method="scott")
            self.bandwidth = float(np.sqrt(self._kde.covariance[0, 0]))
            low = x[x <= x.min() + _TAIL_BW * self.bandwidth]
            high = x[x >= x.max() - _TAIL_BW * self.bandwidth]
            self._low = (float(x.min()), np.sort(low - x.min()))
            self._high = (float(x.max()), np.sort(x.max() - high))
        else:  # constant data: a single Gaussian of a small fixed width (documented)
            self.bandwidth = MIN_BANDWIDTH
            self._const = float(x[0])
        lo = x.min() - _GRID_PAD_BW * self.bandwidth
        hi = x.max() + _GRID_PAD_BW * self.bandwidth
        n_grid = int(np.clip(np.ceil((hi - lo) / (_GRID_STEP_BW * self.bandwidth)), *_GRID_POINTS))
        self._grid = np.linspace(lo, hi, n_grid)
        if self._kde is not None:  # within 8 bandwidths of the data: no underflow, use the fast pdf
            with np.errstate(divide="ignore"):
                self._grid_logpdf = np.log(self._kde.evaluate(self._grid))
            bad = ~np.isfinite(self._grid_logpdf)
            self._grid_logpdf[bad] = self.logpdf_exact(self._grid[bad])
        else:
            self._grid_logpdf = self.logpdf_exact(self._grid)

    def logpdf_exact(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self._kde is None:
            z = (x - self._const) / self.bandwidth
            return -0.5 * z**2 - np.log(self.bandwidth * np.sqrt(2 * np.pi))
        return self._kde.logpdf(x.ravel()).reshape(x.shape)

    def _tail_logpdf(self, x: np.ndarray, c: float, delta: np.ndarray) -> np.ndarray:
        """Exact log density beyond the grid (to double precision), summing only the kernels
        that count. For a point D >= 8 bandwidths outside, a kernel delta further inside
        than the extreme's is smaller than the extreme's by exp(-D delta / h^2) or more;
        kernels with D delta / h^2 > ``_TAIL_EXP`` (ratio < 4e-18, at most a few thousand
        of them: a relative error below 1e-14) are left out. The points are taken in
        groups needing the same number of kernels (a power of two), so a point far
        outside (the RL agents' 9 m/s against DUT's crawl) costs a few kernels, not all
        the data within ``_TAIL_BW`` bandwidths of the extreme."""
        h = self.bandwidth  # c: the nearer extreme; delta: the data's distances inward from it, sorted
        dist = np.abs(x - c)
        need = np.searchsorted(delta, _TAIL_EXP * h * h / np.maximum(dist, h), side="right")
        need = np.minimum(2 ** np.ceil(np.log2(np.maximum(need, 1))).astype(int), len(delta))
        lse = np.empty(len(x))
        for k in np.unique(need).tolist():
            sel = need == k
            d = dist[sel, None] + delta[None, :k]  # every kernel is on the far side of c from x
            z = -0.5 * (d / h) ** 2
            z0 = z[:, :1]  # the extreme's kernel: the largest
            lse[sel] = z0[:, 0] + np.log(np.exp(z - z0).sum(axis=1))
        return lse - np.log(self.n * h * np.sqrt(2 * np.pi))

    @property
    def floor_logpdf(self) -> float:
        """log density at ``BOUNDED_FLOOR_BW`` bandwidths past the data's extremes, the lower
        side's: the bounded NLL's cost of any sample further out."""
        ends = np.array([self._grid[0] + (_GRID_PAD_BW - BOUNDED_FLOOR_BW) * self.bandwidth,
                         self._grid[-1] - (_GRID_PAD_BW - BOUNDED_FLOOR_BW) * self.bandwidth])
        return float(self.logpdf(ends).min())

    def bounded_logpdf(self, x: np.ndarray) -> np.ndarray:
        """``logpdf`` floored at :attr:`floor_logpdf`: a sample far outside the real data
        costs a fixed, finite amount instead of its squared distance in bandwidths."""
        return np.maximum(self.logpdf(x), self.floor_logpdf)

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """log density (1/unit) at ``x`` (finite values): grid cache inside, exact outside."""
        x = np.asarray(x, dtype=float)
        out = np.interp(x, self._grid, self._grid_logpdf)
        if self._kde is None:
            outside = (x < self._grid[0]) | (x > self._grid[-1])
            out[outside] = self.logpdf_exact(x[outside])
            return out
        for mask, (c, delta) in ((x < self._grid[0], self._low), (x > self._grid[-1], self._high)):
            if mask.any():
                out[mask] = self._tail_logpdf(x[mask], c, delta)
        return out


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


def _first_crossing_time(a: np.ndarray, length: int, dt: float) -> float:
    """Time (s, interpolated) at which ``a`` first becomes <= 0, NaN if never; 0 if at start."""
    a = a[:length]
    idx = np.nonzero(a <= 0)[0]
    if not len(idx):
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return 0.0
    frac = a[k - 1] / (a[k - 1] - a[k])
    return (k - 1 + frac) * dt


def classify_outcomes(s: States) -> list[str]:
    """One of :data:`OUTCOMES` per trajectory. The rule:

    1. Who crosses first: the pedestrian passes the crossing point's y (y = 0, the
       vehicle's path) and the vehicle its x (x = 0, its centre); the earlier of the
       two interpolated times wins. If only one happens within the trajectory, that
       agent is first; if neither, the sign of the projected PET at the last sample
       decides (> 0 pedestrian first); if that is undefined: "undecided".
    2. Yielding (pedestrian first only): between the start and the pedestrian's
       crossing (the whole trajectory if it did not cross), the vehicle's speed fell to
       ``<= max(YIELD_SPEED_FRACTION * start speed, YIELD_SPEED_MIN)``.
    """
    out = []
    for r in range(s.shape[0]):
        n = int(s.length[r])
        t_ped = _first_crossing_time(-s.ped_y[r], n, s.dt)
        t_veh = _first_crossing_time(s.veh_x[r], n, s.dt)
        if np.isfinite(t_ped) and np.isfinite(t_veh):
            ped_first: bool | None = t_ped < t_veh
        elif np.isfinite(t_ped):
            ped_first = True
        elif np.isfinite(t_veh):
            ped_first = False
        else:
            k = n - 1
            pet = projected_pet(s.ped_y[r, k], s.ped_speed[r, k], s.ped_heading[r, k],
                                s.veh_x[r, k], s.veh_speed[r, k])
            ped_first = None if not np.isfinite(pet) else bool(pet > 0)
        if ped_first is None:
            out.append("undecided")
        elif not ped_first:
            out.append("vehicle_first")
        else:
            k_end = n if not np.isfinite(t_ped) else int(np.ceil(t_ped / s.dt)) + 1
            v = s.veh_speed[r, : max(k_end, 1)]
            threshold = max(YIELD_SPEED_FRACTION * s.veh_speed[r, 0], YIELD_SPEED_MIN)
            out.append("ped_first_yield" if np.nanmin(v) <= threshold else "ped_first_no_yield")
    return out


def outcome_shares(model_classes: Sequence[str], real_classes: Sequence[str] | None = None,
                   segment: np.ndarray | None = None) -> dict[str, float]:
    """Share of each outcome among the trajectories; with the real classes and each
    row's segment, also ``agreement``: the share of rollouts whose outcome is the real one."""
    n = max(len(model_classes), 1)
    out = {o: sum(c == o for c in model_classes) / n for o in OUTCOMES}
    if real_classes is not None and segment is not None:
        out["agreement"] = float(np.mean([c == real_classes[g] for c, g in zip(model_classes, segment,
                                                                                strict=True)]))
    return out
