"""Driver acceleration control: a first-order low-pass on the policy's target
(paper, "Acceleration control of the driver"), and vehicle kinematics.

a_t = a_{t-1} + (a_target - a_{t-1}) / w_veh, applied once per control step;
``w_veh >= 1`` is dimensionless (w_veh = 1: instantaneous; larger: more sluggish).
After n steps with a constant target the filter has covered 1 - (1 - 1/w)^n of
the gap, so it models neuromuscular and vehicle lag without a delay buffer.

The vehicle drives along y = 0 towards -x with speed v >= 0 (m/s).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pedmujoco.tools.numeric import HALF, ONE, ZERO, any_true

FloatArray = npt.NDArray[np.float64]


def lowpass_accel(a_prev: npt.ArrayLike, a_target: npt.ArrayLike,
                  w_veh: npt.ArrayLike) -> FloatArray:
    """One control step of the low-pass: a_prev + (a_target - a_prev) / w_veh (m/s^2)."""
    w = np.asarray(w_veh, dtype=float)
    if any_true(w < ONE):
        raise ValueError("w_veh must be >= 1 (1 = instantaneous)")
    a0 = np.asarray(a_prev, dtype=float)
    return a0 + (np.subtract(a_target, a0)) / w


def integrate_vehicle(x: npt.ArrayLike, v: npt.ArrayLike, a: npt.ArrayLike,
                      dt: float | FloatArray) -> tuple[FloatArray, FloatArray]:
    """Move the vehicle towards -x for ``dt`` s at constant acceleration ``a`` (m/s^2).

    Speed ``v`` (m/s, >= 0) never goes below 0: no reversing. If the vehicle would
    stop within dt it stops exactly, having travelled v^2 / (2|a|).
    Returns (x_new (m), v_new (m/s)).
    """
    v0 = np.maximum(v, ZERO)
    acc = np.asarray(a, dtype=float)
    v1 = v0 + acc * dt
    stops = v1 < ZERO  # implies a < 0
    dist = dt * (v0 + HALF * acc * dt)  # m, constant acceleration over dt
    if not any_true(stops):
        return np.subtract(x, dist), v1
    safe_a = np.where(stops, acc, -1.0)
    dist = np.where(stops, v0**2 / (-2.0 * safe_a), dist)
    return np.subtract(x, dist), np.maximum(v1, 0.0)
