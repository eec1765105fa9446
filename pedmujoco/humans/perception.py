"""Bayesian perception: constant-velocity Kalman filters (paper, "Bayesian visual perception").

Each agent's belief about the other agent is a Kalman filter over a
constant-velocity state, fed one noisy position observation per simulation
step with the sd of eq. (1)/(2) (``pedmujoco.humans.vision``):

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

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from pedmujoco.tools.numeric import const
from pedmujoco.tools.state_dict import get_arrays, set_arrays

FloatArray = npt.NDArray[np.float64]
IndexLike = npt.ArrayLike  # bool mask (N,) or integer indices (k,)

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
    """A bank of independent constant-velocity Kalman filters: ``dim_pos`` axes in ``N`` envs.

    Why not matrices: F, H, Q and a diagonal R never couple the axes, so with a
    block-diagonal initial covariance each axis is an independent [pos, vel]
    filter whose update is scalar. The code runs those scalar equations on
    (N, dim_pos) arrays (no matmul, no inverse): about 5x faster at N = 1, which
    is what the single-episode env pays per step. The equations are filterpy's
    ``KalmanFilter`` ones (standard covariance form, equal to its Joseph form up
    to rounding); ``tests/test_perception.py`` checks agreement.

    Axes may have their own process noise (``accel_sd`` per axis), so one bank can
    hold beliefs about different kinds of target: the simulator tracks the
    vehicle's x (the pedestrian's belief) and the pedestrian's x and y (the
    driver's belief) as three axes of one bank, one call per step for both agents.

    Attributes (read-only views assembled on demand):
        x: state means, shape (N, n), n = 2 * dim_pos, order [pos..., vel...] (m, m/s).
        P: state covariances, shape (N, n, n).
    """

    def __init__(self, n_envs: int, dim_pos: int, dt: float,
                 accel_sd: float | npt.ArrayLike) -> None:
        if int(dim_pos) < 1:
            raise ValueError(f"dim_pos must be >= 1, got {dim_pos}")
        self.n_envs = int(n_envs)
        self.dim_pos = dp = int(dim_pos)
        self.n = 2 * dp
        self.dt = float(dt)  # s
        sd = np.asarray(accel_sd, dtype=float)
        if sd.ndim == 0:
            sd = np.full(dp, float(sd))
        if sd.shape != (dp,) or not np.all(sd >= 0):
            raise ValueError(f"accel_sd must be >= 0, a scalar or one per axis ({dp}), got {accel_sd!r}")
        self.accel_sd = sd.copy()  # m/s^2, per axis
        self.F = cv_transition(dp, self.dt)
        self.H = cv_observation(dp)
        q1 = [cv_process_noise(1, self.dt, a) for a in self.accel_sd]  # one [pos, vel] block per axis
        self.Q = np.zeros((self.n, self.n))
        for ax, q in enumerate(q1):
            sel = np.ix_([ax, ax + dp], [ax, ax + dp])
            self.Q[sel] = q
        self._q00 = np.array([q[0, 0] for q in q1])  # m^2, per axis
        self._q01 = np.array([q[0, 1] for q in q1])  # m^2/s
        self._q11 = np.array([q[1, 1] for q in q1])  # m^2/s^2
        # p00 + 2 dt p01 + dt^2 p11 + q00 == p00 + dt (p01 + p01_pred) + (q00 - dt q01):
        # the predicted p01 serves twice, two array operations fewer per step.
        self._q00_fused = self._q00 - self.dt * self._q01
        self._dt = const(self.dt)  # for the per-step arithmetic (pedmujoco.tools.numeric)
        shape = (self.n_envs, dp)
        self._xp = np.zeros(shape)  # m
        self._xv = np.zeros(shape)  # m/s
        self._p00 = np.ones(shape)  # m^2
        self._p01 = np.zeros(shape)  # m^2/s
        self._p11 = np.ones(shape)  # m^2/s^2

    STATE = ("_xp", "_xv", "_p00", "_p01", "_p11")
    """The arrays that make up the bank's state: means and the per-axis 2x2 covariances."""

    def state_dict(self) -> dict[str, FloatArray]:
        return get_arrays(self, self.STATE)

    def load_state_dict(self, state: Mapping[str, FloatArray]) -> None:
        set_arrays(self, self.STATE, state, "BatchKalman")

    def reset(self, mask_or_indices: IndexLike, mean: npt.ArrayLike,
              cov: npt.ArrayLike) -> None:
        """Set the belief of the selected envs; ``mean`` (k, n), ``cov`` (k, n, n) (broadcast).

        ``cov`` must not couple different axes (the CV model never creates such terms).
        """
        idx = _as_indices(mask_or_indices, self.n_envs)
        dp, n = self.dim_pos, self.n
        m = np.broadcast_to(np.asarray(mean, dtype=float), (idx.size, n))
        c = np.broadcast_to(np.asarray(cov, dtype=float), (idx.size, n, n))
        ia = np.arange(dp)
        block = np.zeros((n, n), dtype=bool)
        block[ia, ia] = block[ia, ia + dp] = block[ia + dp, ia] = block[ia + dp, ia + dp] = True
        if np.any(c[:, ~block] != 0):
            raise ValueError("BatchKalman.reset: cov couples different axes; not a CV-model belief")
        self._xp[idx], self._xv[idx] = m[:, :dp], m[:, dp:]
        self._p00[idx] = c[:, ia, ia]
        self._p01[idx] = c[:, ia, ia + dp]
        self._p11[idx] = c[:, ia + dp, ia + dp]

    def reset_diagonal(self, idx: npt.NDArray[np.intp] | slice, pos: FloatArray, vel: FloatArray,
                       pos_var: FloatArray, vel_var: FloatArray) -> None:
        """``reset(idx, [pos, vel], diag(pos_var, vel_var))`` without building (k, n, n) matrices
        (context tracks start beliefs every step); each (k, dim_pos), m, m/s, m^2, (m/s)^2."""
        self._xp[idx], self._xv[idx] = pos, vel
        self._p00[idx], self._p01[idx], self._p11[idx] = pos_var, 0.0, vel_var

    def predict(self) -> None:
        """Propagate beliefs one dt (x += v dt; P = F P F' + Q).

        With :meth:`update`, the textbook two-stage form of the step the simulator takes
        fused (:meth:`predict_update`); the tests hold the fused step to it and to filterpy."""
        dt = self.dt
        p01, p11 = self._p01, self._p11
        self._xp = self._xp + dt * self._xv
        self._p00 = self._p00 + dt * (2.0 * p01 + dt * p11) + self._q00
        self._p01 = p01 + dt * p11 + self._q01
        self._p11 = p11 + self._q11

    def update(self, z: npt.ArrayLike, sd: npt.ArrayLike) -> None:
        """Fuse position observations.

        Args:
            z: observed positions (m), shape (N, dim_pos) (or (N,) when dim_pos = 1).
            sd: observation-noise sd (m), shape (N,) (the same on every axis) or
                (N, dim_pos) (per axis).
        """
        z_arr, r = self._observation(z, sd)
        self._update(slice(None), z_arr, r)

    def _observation(self, z: npt.ArrayLike, sd: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """z as (N, dim_pos) and the observation variance R as (N, 1) or (N, dim_pos)."""
        z_arr = np.asarray(z, dtype=float)
        if z_arr.shape != (self.n_envs, self.dim_pos):
            z_arr = z_arr.reshape(self.n_envs, self.dim_pos)
        sd_arr = np.asarray(sd, dtype=float)
        # (N, 1) for one sd per env: broadcasts over the axes in the scalar equations.
        if sd_arr.ndim <= 1:
            sd_arr = sd_arr.reshape(-1, 1)
        return z_arr, sd_arr * sd_arr

    def _update(self, idx: slice | npt.NDArray[np.intp], z: FloatArray, r: FloatArray) -> None:
        p00, p01, p11 = self._p00[idx], self._p01[idx], self._p11[idx]
        s = p00 + r  # innovation variance, m^2
        k0, k1 = p00 / s, p01 / s  # Kalman gain for pos and vel
        y = z - self._xp[idx]  # innovation, m
        self._xp[idx] = self._xp[idx] + k0 * y
        self._xv[idx] = self._xv[idx] + k1 * y
        # New values first: with a slice, p00/p01/p11 are views of the stored arrays.
        new00, new01, new11 = k0 * r, k1 * r, p11 - k1 * p01
        self._p00[idx], self._p01[idx], self._p11[idx] = new00, new01, new11

    def predict_update(self, z: npt.ArrayLike, sd: npt.ArrayLike) -> None:
        """``predict()`` then ``update(z, sd)`` on every env, fused: the same equations
        without storing the prediction in between (equal up to rounding, tested).
        This is the simulator's per-step call."""
        dt = self._dt
        z_arr, r = self._observation(z, sd)
        p01_prior, p11 = self._p01, self._p11
        xp = self._xp + dt * self._xv
        p01 = p01_prior + dt * p11 + self._q01
        p00 = self._p00 + dt * (p01_prior + p01) + self._q00_fused
        p11 = p11 + self._q11
        s = p00 + r
        k0, k1 = p00 / s, p01 / s
        y = z_arr - xp
        self._xp = xp + k0 * y
        self._xv = self._xv + k1 * y
        self._p00, self._p01, self._p11 = k0 * r, k1 * r, p11 - k1 * p01

    @property
    def x(self) -> FloatArray:
        """State means (N, n), order [pos..., vel...]."""
        return np.concatenate([self._xp, self._xv], axis=1)

    @property
    def P(self) -> FloatArray:  # noqa: N802  (Kalman notation)
        """State covariances (N, n, n)."""
        dp = self.dim_pos
        out = np.zeros((self.n_envs, self.n, self.n))
        ia = np.arange(dp)
        out[:, ia, ia] = self._p00
        out[:, ia, ia + dp] = out[:, ia + dp, ia] = self._p01
        out[:, ia + dp, ia + dp] = self._p11
        return out

    @property
    def pos(self) -> FloatArray:
        """Believed position (m): (N,) if dim_pos = 1 else (N, 2)."""
        return self._squeeze(self._xp)

    @property
    def vel(self) -> FloatArray:
        """Believed velocity (m/s): (N,) if dim_pos = 1 else (N, 2)."""
        return self._squeeze(self._xv)

    @property
    def pos_var(self) -> FloatArray:
        """Position variance (m^2): (N,) if dim_pos = 1 else (N, 2) per axis."""
        return self._squeeze(self._p00)

    @property
    def vel_var(self) -> FloatArray:
        """Velocity variance (m^2/s^2): (N,) if dim_pos = 1 else (N, 2) per axis."""
        return self._squeeze(self._p11)

    def _squeeze(self, a: FloatArray) -> FloatArray:
        """A read-only view (no copy: the simulator reads these every step)."""
        out = a[:, 0] if self.dim_pos == 1 else a[:]
        out.flags.writeable = False
        return out


def _as_indices(mask_or_indices: IndexLike, n: int) -> npt.NDArray[np.intp]:
    a = np.asarray(mask_or_indices)
    if a.dtype == bool:
        if a.shape != (n,):
            raise ValueError(f"boolean mask must have shape ({n},), got {a.shape}")
        return np.flatnonzero(a)
    return a.astype(np.intp).reshape(-1)
