"""Bayesian perception: constant-velocity Kalman filters (paper, "Bayesian visual perception").

Each agent's belief about the other agent is a Kalman filter over a
constant-velocity state, fed one noisy position observation per simulation
step with the sd of eq. (1)/(2) (``pedmujoco.vision``):

- pedestrian perceiving the vehicle: ``dim_pos = 1``, state ``[x, vx]``,
  observation ``x`` (the vehicle's longitudinal position);
- driver perceiving the pedestrian: ``dim_pos = 2``, state ``[x, y, vx, vy]``,
  observation ``(x, y)``.

Process noise is the discrete white-noise-acceleration model
(``filterpy.common.Q_discrete_white_noise``) with acceleration sd ``accel_sd``
(m/s^2): it says how much the filter expects the target's velocity to wander
between steps, i.e. how fast the belief forgets.

``KalmanBelief`` (one target, filterpy) is the reference; ``BatchKalman`` is the
same filter for ``N`` environments in plain numpy, checked against it in
``tests/test_perception.py``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

FloatArray = npt.NDArray[np.float64]
IndexLike = npt.ArrayLike  # bool mask (N,) or integer indices (k,)

VEHICLE_ACCEL_SD = 2.0  # m/s^2, default process-noise sd for a perceived vehicle
"""A braking or accelerating car changes speed by ~1-3 m/s^2 (action range [-5, 3])."""
PEDESTRIAN_ACCEL_SD = 1.0  # m/s^2, default process-noise sd for a perceived pedestrian
"""One ballistic step changes walking speed by up to ~1 m/s in ~0.8 s."""


def cv_transition(dim_pos: int, dt: float) -> FloatArray:
    """Constant-velocity transition F for state [pos (dim_pos), vel (dim_pos)]; dt in s."""
    n = 2 * dim_pos
    f = np.eye(n)
    f[:dim_pos, dim_pos:] = dt * np.eye(dim_pos)
    return f


def cv_observation(dim_pos: int) -> FloatArray:
    """Observation matrix H: positions only."""
    h = np.zeros((dim_pos, 2 * dim_pos))
    h[:, :dim_pos] = np.eye(dim_pos)
    return h


def cv_process_noise(dim_pos: int, dt: float, accel_sd: float) -> FloatArray:
    """White-noise-acceleration Q (order [pos..., vel...]) with acceleration sd in m/s^2."""
    return np.asarray(Q_discrete_white_noise(dim=2, dt=dt, var=accel_sd**2,
                                             block_size=dim_pos, order_by_dim=False),
                      dtype=float)


class KalmanBelief:
    """Reference single-target belief on ``filterpy.kalman.KalmanFilter``."""

    def __init__(self, dim_pos: int, dt: float, accel_sd: float,
                 mean: npt.ArrayLike, cov: npt.ArrayLike) -> None:
        if dim_pos not in (1, 2):
            raise ValueError("dim_pos must be 1 or 2")
        n = 2 * dim_pos
        self.dim_pos = dim_pos
        self.kf = KalmanFilter(dim_x=n, dim_z=dim_pos)
        self.kf.F = cv_transition(dim_pos, dt)
        self.kf.H = cv_observation(dim_pos)
        self.kf.Q = cv_process_noise(dim_pos, dt, accel_sd)
        self.kf.x = np.asarray(mean, dtype=float).reshape(n, 1)
        self.kf.P = np.asarray(cov, dtype=float).reshape(n, n).copy()

    def predict(self) -> None:
        """Propagate the belief one step of dt under constant velocity."""
        self.kf.predict()

    def update(self, z: npt.ArrayLike, sd: npt.ArrayLike) -> None:
        """Fuse a position observation ``z`` (m) with noise sd (m; scalar or per axis)."""
        sd_arr = np.broadcast_to(np.asarray(sd, dtype=float), (self.dim_pos,))
        self.kf.update(np.asarray(z, dtype=float).reshape(self.dim_pos),
                       R=np.diag(sd_arr**2))

    @property
    def x(self) -> FloatArray:
        """State mean, shape (n,)."""
        return np.asarray(self.kf.x, dtype=float).reshape(-1)

    @property
    def P(self) -> FloatArray:  # noqa: N802  (Kalman notation)
        """State covariance, shape (n, n)."""
        return np.asarray(self.kf.P, dtype=float)


class BatchKalman:
    """``N`` independent constant-velocity Kalman filters, vectorised over environments.

    Same equations as filterpy's ``KalmanFilter`` (including its Joseph-form
    covariance update), so the two agree to rounding.

    Attributes:
        x: state means, shape (N, n), n = 2 * dim_pos, order [pos..., vel...] (m, m/s).
        P: state covariances, shape (N, n, n).
    """

    def __init__(self, n_envs: int, dim_pos: int, dt: float, accel_sd: float) -> None:
        if dim_pos not in (1, 2):
            raise ValueError("dim_pos must be 1 or 2")
        self.n_envs = int(n_envs)
        self.dim_pos = int(dim_pos)
        self.n = 2 * self.dim_pos
        self.dt = float(dt)  # s
        self.accel_sd = float(accel_sd)  # m/s^2
        self.F = cv_transition(self.dim_pos, self.dt)
        self.H = cv_observation(self.dim_pos)
        self.Q = cv_process_noise(self.dim_pos, self.dt, self.accel_sd)
        self.x: FloatArray = np.zeros((self.n_envs, self.n))
        self.P: FloatArray = np.broadcast_to(np.eye(self.n), (self.n_envs, self.n, self.n)).copy()

    def reset(self, mask_or_indices: IndexLike, mean: npt.ArrayLike,
              cov: npt.ArrayLike) -> None:
        """Set the belief of the selected envs; ``mean`` (k, n), ``cov`` (k, n, n) (broadcast)."""
        idx = _as_indices(mask_or_indices, self.n_envs)
        self.x[idx] = np.broadcast_to(np.asarray(mean, dtype=float), (idx.size, self.n))
        self.P[idx] = np.broadcast_to(np.asarray(cov, dtype=float), (idx.size, self.n, self.n))

    def predict(self, mask: IndexLike | None = None) -> None:
        """Propagate beliefs one dt; all envs, or only those selected by ``mask``."""
        if mask is None:
            self.x = self.x @ self.F.T
            self.P = self.F @ self.P @ self.F.T + self.Q
            return
        idx = _as_indices(mask, self.n_envs)
        self.x[idx] = self.x[idx] @ self.F.T
        self.P[idx] = self.F @ self.P[idx] @ self.F.T + self.Q

    def update(self, z: npt.ArrayLike, sd: npt.ArrayLike, mask: IndexLike | None = None) -> None:
        """Fuse position observations.

        Args:
            z: observed positions (m), shape (N, dim_pos) (or (N,) when dim_pos = 1).
            sd: observation-noise sd (m), shape (N,) (isotropic) or (N, dim_pos).
            mask: optional subset of envs to update (others untouched); z and sd
                are still full-size (N, ...).
        """
        dp = self.dim_pos
        z_arr = np.asarray(z, dtype=float).reshape(self.n_envs, dp)
        sd_arr = np.asarray(sd, dtype=float)
        if sd_arr.ndim <= 1:
            sd_arr = np.broadcast_to(sd_arr.reshape(-1, 1), (self.n_envs, dp))
        sd_arr = np.broadcast_to(sd_arr, (self.n_envs, dp))
        idx = np.arange(self.n_envs) if mask is None else _as_indices(mask, self.n_envs)
        x, p = self.x[idx], self.P[idx]
        r = np.zeros((idx.size, dp, dp))
        r[:, np.arange(dp), np.arange(dp)] = sd_arr[idx] ** 2
        h = self.H
        y = z_arr[idx] - x @ h.T  # (k, dp) innovation
        pht = p @ h.T  # (k, n, dp)
        s = h @ pht + r  # (k, dp, dp)
        k_gain = pht @ np.linalg.inv(s)  # (k, n, dp)
        x = x + (k_gain @ y[:, :, None])[:, :, 0]
        i_kh = np.eye(self.n) - k_gain @ h
        p = i_kh @ p @ np.swapaxes(i_kh, 1, 2) + k_gain @ r @ np.swapaxes(k_gain, 1, 2)
        self.x[idx] = x
        self.P[idx] = p

    @property
    def pos(self) -> FloatArray:
        """Believed position (m): (N,) if dim_pos = 1 else (N, 2)."""
        return self._squeeze(self.x[:, : self.dim_pos])

    @property
    def vel(self) -> FloatArray:
        """Believed velocity (m/s): (N,) if dim_pos = 1 else (N, 2)."""
        return self._squeeze(self.x[:, self.dim_pos:])

    @property
    def pos_var(self) -> FloatArray:
        """Position variance (m^2): (N,) if dim_pos = 1 else (N, 2) per axis."""
        d = np.diagonal(self.P, axis1=1, axis2=2)
        return self._squeeze(d[:, : self.dim_pos])

    @property
    def vel_var(self) -> FloatArray:
        """Velocity variance (m^2/s^2): (N,) if dim_pos = 1 else (N, 2) per axis."""
        d = np.diagonal(self.P, axis1=1, axis2=2)
        return self._squeeze(d[:, self.dim_pos:])

    def _squeeze(self, a: FloatArray) -> FloatArray:
        return a[:, 0].copy() if self.dim_pos == 1 else a.copy()


def draw_initial_belief(true_pos: npt.ArrayLike, true_vel: npt.ArrayLike,
                        pos_sd: npt.ArrayLike, vel_sd: npt.ArrayLike,
                        rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Initial belief: mean drawn from Gaussians centred at the truth, cov = diag(sd^2).

    Paper: "perceived position and speed are drawn from Gaussian distributions
    centred at the true values, with standard deviations determined by the visual
    noise and by the variability of speed observed in the data".

    Args:
        true_pos: (k,) for dim_pos = 1 or (k, 2) (m).
        true_vel: same shape as ``true_pos`` (m/s).
        pos_sd: position sd (m), broadcastable to ``true_pos`` (e.g. (k,) or (k, 1)
            for dim 2 — a (k,) sd is applied to both axes).
        vel_sd: velocity sd (m/s), broadcastable likewise.
        rng: numpy Generator (the only source of randomness).

    Returns:
        mean (k, n) and cov (k, n, n), n = 2 * dim_pos, order [pos..., vel...],
        ready for ``BatchKalman.reset``.
    """
    pos = np.asarray(true_pos, dtype=float)
    vel = np.asarray(true_vel, dtype=float)
    if pos.ndim == 1:
        pos, vel = pos[:, None], vel[:, None]
    k, dp = pos.shape
    p_sd = _sd_like(pos_sd, k, dp)
    v_sd = _sd_like(vel_sd, k, dp)
    mean = np.concatenate([pos + p_sd * rng.standard_normal((k, dp)),
                           vel + v_sd * rng.standard_normal((k, dp))], axis=1)
    var = np.concatenate([p_sd**2, v_sd**2], axis=1)  # (k, n)
    cov = np.zeros((k, 2 * dp, 2 * dp))
    cov[:, np.arange(2 * dp), np.arange(2 * dp)] = var
    return mean, cov


def _sd_like(sd: npt.ArrayLike, k: int, dp: int) -> FloatArray:
    a = np.asarray(sd, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    return np.broadcast_to(a, (k, dp)).astype(float)


def _as_indices(mask_or_indices: IndexLike, n: int) -> npt.NDArray[np.intp]:
    a = np.asarray(mask_or_indices)
    if a.dtype == bool:
        if a.shape != (n,):
            raise ValueError(f"boolean mask must have shape ({n},), got {a.shape}")
        return np.flatnonzero(a)
    return a.astype(np.intp).reshape(-1)
