"""What a Bayesian optimisation run is asked: its ``gp_minimize`` settings and the box,
both checked before anything runs.

Why its own module: the settings are the fitter's options (``python -m fitting.fit``, the
study's fit tasks) and part of every checkpoint (``fitting.optimise.bo_checkpoint``), so
the commands, the checkpoint and the loop (``fitting.optimise.bo``) read them from here
without importing the loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class BOSettings:
    """Settings of one ``gp_minimize`` run (all of them go into the checkpoint)."""

    n_calls: int = 500
    """Objective evaluations in total, the initial random ones included (paper: 500)."""
    n_initial: int = 100
    """Initial uniform random points before the GP drives the search (paper: 100)."""
    seed: int = 0
    """``random_state`` of gp_minimize: initial points, GP restarts, acquisition samples."""
    acq_func: str = "EI"
    """Acquisition function (paper: Expected Improvement)."""
    xi: float = 0.01
    """EI exploration margin, in objective units (skopt default)."""
    acq_optimizer: str = "sampling"
    """How EI is maximised: "sampling" (best of ``n_points`` random points) or "lbfgs"
    (that, then L-BFGS from the best few). "sampling" keeps 500 iterations in budget on
    2 cores (see bench/fit_speed.py and docs/fitting.md)."""
    n_points: int = 2000
    """Random candidate points EI is evaluated at, per iteration. Cost ~ n_points x n^2
    (n = points so far): 10000 (skopt's default) took 3.2 s an iteration at n = 500."""
    n_restarts_optimizer: int = 5
    """L-BFGS restarts of the acquisition (only with acq_optimizer="lbfgs")."""
    gp_restarts: int = 0
    """Extra random restarts of the GP's kernel hyper-parameter fit (skopt's own GP uses
    2). Each restart is a full L-BFGS of the marginal likelihood: at n = 500 points a fit
    took 13.5 s with 2 restarts and 2.6 s with none, and the fit is redone every
    iteration. With 0 the fit starts from the kernel's initial values only."""
    gp_refit_every: int = 10
    """Optimise the GP's kernel hyper-parameters on every k-th GP fit only; the fits in
    between condition on all points with the last fitted ones (``fitting.optimise.gp_refit``).
    1 = skopt's behaviour (a full L-BFGS of the marginal likelihood every iteration, 2.6 s
    at n = 500, four fifths of a 500-iteration fit; docs/fitting.md "Speed")."""
    noise: str | float = "gaussian"
    """GP observation noise: "gaussian" learns it (the objective is a Monte-Carlo
    estimate, so it is noisy even with common random numbers)."""

    def __post_init__(self) -> None:
        if self.n_calls < 1:
            raise ValueError(f"n_calls (--iters) must be >= 1, got {self.n_calls}")
        if not 1 <= self.n_initial <= self.n_calls:
            raise ValueError(
                f"n_initial (--initial) must be in [1, n_calls={self.n_calls}], got {self.n_initial}"
            )
        if self.acq_optimizer not in ("sampling", "lbfgs"):
            raise ValueError(f"acq_optimizer must be 'sampling' or 'lbfgs', got {self.acq_optimizer!r}")
        if self.gp_restarts < 0:
            raise ValueError(f"gp_restarts must be >= 0, got {self.gp_restarts}")
        if self.n_points < 1:
            raise ValueError(f"n_points must be >= 1, got {self.n_points}")
        if self.gp_refit_every < 1:
            raise ValueError(f"gp_refit_every must be >= 1, got {self.gp_refit_every}")


def check_bounds(bounds: Mapping[str, tuple[float, float]]) -> None:
    """Finite, strictly increasing bounds (the physical check lives with the parameters)."""
    for name, (lo, hi) in bounds.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds of {name}: need finite low < high, got ({lo}, {hi})")
