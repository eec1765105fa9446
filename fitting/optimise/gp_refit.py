"""skopt's Gaussian process with its kernel hyper-parameters re-fitted every k-th fit only.

Why: gp_minimize re-fits the GP after every evaluation, and each fit runs L-BFGS on the
marginal likelihood (tens of Cholesky factorisations plus the gradient tensor, O(n^3)
each); at n = 500 points that was 2.6 s an iteration, four fifths of a 500-iteration
fit. Between two hyper-parameter fits the length scales, amplitude and noise level
barely move (one new point among hundreds), so the GP in between is conditioned on
all points with the hyper-parameters of the last fit: one Cholesky instead of an
optimisation. This is skopt's own estimator passed as ``base_estimator``, so
gp_minimize's semantics (EI, initial points, random stream) are unchanged; with
``refit_every=1`` it is exactly skopt's GP.

skopt clones the estimator before every fit (``sklearn.base.clone`` deep-copies the
parameters), so the schedule lives in a :class:`RefitSchedule` that survives the copy
(``__deepcopy__`` returns itself): one schedule per optimisation run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import clone
from sklearn.utils import check_array
from skopt.learning import GaussianProcessRegressor
from skopt.learning.gaussian_process.gpr import _param_for_white_kernel_in_Sum


class RefitSchedule:
    """Counts the fits of one run and keeps the kernel of the last hyper-parameter fit."""

    def __init__(self, every: int) -> None:
        if every < 1:
            raise ValueError(f"gp_refit_every must be >= 1, got {every}")
        self.every = every
        self.fits = 0
        self.kernel: Any = None  # fitted kernel, learned noise level included
        self.optimised = 0  # how many fits ran the hyper-parameter optimiser

    def __deepcopy__(self, memo: dict[int, Any]) -> RefitSchedule:
        return self  # shared by every clone of the estimator (module doc)


class ScheduledGP(GaussianProcessRegressor):  # type: ignore[misc]  # skopt is untyped
    """skopt's GP; the kernel's hyper-parameters are optimised on fits 0, k, 2k, ... only."""

    def __init__(self, kernel: Any = None, alpha: float = 1e-10, optimizer: Any = "fmin_l_bfgs_b",
                 n_restarts_optimizer: int = 0, normalize_y: bool = False, copy_X_train: bool = True,
                 random_state: Any = None, noise: Any = None, schedule: RefitSchedule | None = None
                 ) -> None:
        super().__init__(kernel=kernel, alpha=alpha, optimizer=optimizer,
                         n_restarts_optimizer=n_restarts_optimizer, normalize_y=normalize_y,
                         copy_X_train=copy_X_train, random_state=random_state, noise=noise)
        self.schedule = schedule

    def fit(self, X: np.ndarray, y: np.ndarray) -> ScheduledGP:  # noqa: N803  (sklearn's names)
        s = self.schedule
        if s is None:
            return super().fit(X, y)  # type: ignore[no-any-return]
        k, s.fits = s.fits, s.fits + 1
        if s.kernel is None or k % s.every == 0:
            super().fit(X, y)
            s.kernel = self._kernel_with_noise()
            s.optimised += 1
            return self
        # Condition on all points with the last fitted hyper-parameters (no optimiser);
        # the kernel holds its WhiteKernel already, so skopt adds none.
        self.kernel, self.optimizer = clone(s.kernel), None
        return super().fit(X, y)  # type: ignore[no-any-return]

    def predict(self, X: Any, return_std: bool = False, return_cov: bool = False,  # noqa: N803
                return_mean_grad: bool = False, return_std_grad: bool = False) -> Any:
        """skopt's ``predict``; the mean and sd alone (what EI by sampling asks for) with
        the posterior variance through a matrix product instead of skopt's three-operand
        ``einsum`` (a loop without BLAS: 0.86 s for 2000 candidates at n = 450, the
        largest cost of an iteration without a hyper-parameter fit). Same formula,
        diag(K**) - rowsum((K* K^-1) . K*); equal to skopt's to rounding (tests)."""
        if return_cov or return_mean_grad or return_std_grad or not return_std \
                or not hasattr(self, "X_train_"):
            return super().predict(X, return_std=return_std, return_cov=return_cov,
                                   return_mean_grad=return_mean_grad, return_std_grad=return_std_grad)
        X = check_array(X)  # noqa: N806
        k_trans = self.kernel_(X, self.X_train_)
        y_mean = self.y_train_std_ * k_trans.dot(self.alpha_) + self.y_train_mean_
        y_var = self.kernel_.diag(X) - np.einsum("ij,ij->i", k_trans @ self.K_inv_, k_trans)
        y_var = np.maximum(y_var, 0.0)  # rounding can make it slightly negative (skopt: a warning)
        return y_mean, np.sqrt(y_var * self.y_train_std_**2)

    def _kernel_with_noise(self) -> Any:
        """The fitted kernel with its learned noise level put back (skopt zeroes it in
        ``kernel_`` after the fit, for the noise-free prediction)."""
        kernel = clone(self.kernel_)
        present, name = _param_for_white_kernel_in_Sum(kernel)
        if present and self.noise_ is not None:
            kernel.set_params(**{name + "__noise_level": self.noise_})
        return kernel
