"""The KDE of one feature's real values that the forward NLL scores model samples under
(``fitting.measures.metrics``): a 1-D Gaussian KDE with Scott's bandwidth.

Why its own module: the KDE is evaluated through a fine grid cache of
``gaussian_kde.logpdf`` (linear interpolation, exact ``logpdf`` outside the grid), because
fitting calls it on hundreds of thousands of samples per objective; a test checks it
against the exact KDE. The cache, its exact tails and the bounded NLL's floor are numerics
of their own, apart from how the scores average over segments and features.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import gaussian_kde

# Kernel density: grid cache and degenerate-data fallback
_GRID_STEP_BW = 0.02  # grid spacing in bandwidths: log-density interpolation error <~ 1e-4 nats
_GRID_POINTS = (256, 20000)  # bounds on the number of grid points
_GRID_PAD_BW = 8.0  # bandwidths beyond the data's extremes covered by the grid
_TAIL_BW = 6.0  # data within this many bandwidths of an extreme carry the tail beyond the grid
_TAIL_EXP = 40.0  # beyond the grid, kernels smaller than the extreme's by exp(-this) are left out
MIN_BANDWIDTH = 1e-3  # in the feature's unit; used only when the real data is constant
BOUNDED_FLOOR_BW = 3.0  # bounded NLL: the density is floored at its value this many bandwidths
# past the real data's extremes (the lower of the two sides), docs/fitting.md "Bounded NLL"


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
