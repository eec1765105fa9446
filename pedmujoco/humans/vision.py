"""Noisy visual input (paper eq. 1) and gaze-dependent acuity (paper eq. 2).

The ego agent perceives the other agent's position from the visual angle below
the horizon, corrupted by a constant Gaussian angular noise of sd ``nu`` (rad).
Mapped back to distance, that angular noise gives a position sd that grows
steeply with distance (eq. 1). For the pedestrian the sd is further scaled by
the inverse of the relative acuity at the vehicle's eccentricity from the gaze
direction (Watson 2014 midget-RGC density), so peripheral vision is almost
blind and where the pedestrian looks matters.

All functions are pure and vectorised: inputs are scalars or numpy arrays that
broadcast together (typically shape ``(N,)`` for ``N`` environments).

Frame: origin at the crossing point, ``x`` along the road, ``y`` across it.
Headings are measured from ``+y``, positive towards ``+x``, so heading
``theta`` has direction ``(sin theta, cos theta)``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from pedmujoco.tools.numeric import ONE, PI, TWO_PI, const

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]

MIN_DISTANCE = 0.1  # m; inter-agent distance d is clipped to this before eq. (1)
"""Eq. (1) has h/d -> inf as d -> 0; below 10 cm the agents overlap anyway."""

MAX_ANGLE_BELOW_HORIZON = np.pi / 2 - 1e-6  # rad
"""atan(h/d) + nu is clipped below pi/2: beyond it tan() changes sign and eq. (1)
would give sd > |d_l|. At the clip, tan is huge and sd -> |d_l| (no information)."""

# Watson (2014) midget-RGC density, temporal meridian parameters used by the paper.
WATSON_A_K = 0.9729  # dimensionless weight of the inverse-square term
WATSON_R2_K = 1.084  # deg
WATSON_RE_K = 7.633  # deg
WATSON_DGF0 = 33163.2  # deg^-2, peak density; cancels in the relative acuity
ACUITY_DELTA = 1e-5  # paper's delta in eq. (2), numerical safeguard only

# The same numbers as 0-d arrays for the per-step arithmetic (see pedmujoco.tools.numeric),
# one per paper symbol.
_MIN_DISTANCE = const(MIN_DISTANCE)
_MAX_ANGLE = const(MAX_ANGLE_BELOW_HORIZON)
_A_K = const(WATSON_A_K)
_R2_K = const(WATSON_R2_K)
_RE_K = const(WATSON_RE_K)
_ACUITY_DELTA = const(ACUITY_DELTA)


def position_noise_sd(d_long: ArrayLike, d: ArrayLike, eye_height: ArrayLike,
                      nu: ArrayLike) -> FloatArray:
    """Position-noise sd (m) of the other agent along its line of approach, eq. (1).

    sigma = |d_l| * (1 - h / (d * tan(atan(h/d) + nu)))

    Args:
        d_long: other agent's longitudinal distance to the crossing point (m).
        d: distance between the two agents (m); clipped to ``MIN_DISTANCE``.
        eye_height: ego eye height h (m).
        nu: angular noise sd (rad) of the visual angle below the horizon.

    The angle ``atan(h/d) + nu`` is clipped below pi/2 so that the result stays in
    ``[0, |d_l|]`` for any nu >= 0.
    """
    d = np.maximum(d, _MIN_DISTANCE)
    h = np.asarray(eye_height, dtype=float)
    angle = np.minimum(np.arctan(h / d) + nu, _MAX_ANGLE)  # rad below the horizon
    return np.abs(d_long) * (ONE - h / (d * np.tan(angle)))


def watson_relative_acuity(ecc_deg: ArrayLike) -> FloatArray:
    """Relative acuity alpha(e) = sqrt(d_gf(e) / d_gf(0)), 1 at the fovea.

    Watson (2014): d_gf(e) = d_gf0 [a_k (1 + e / r2_k)^-2 + (1 - a_k) exp(-e / re_k)].
    Acuity is taken as proportional to the square root of midget-RGC density, so d_gf0
    cancels. ``ecc_deg`` in degrees; its sign is ignored. About 0.129 at 10 deg and
    0.0117 at 90 deg.
    """
    e = np.abs(ecc_deg)
    q = ONE + e / _R2_K
    rel_density = _A_K / (q * q) + (ONE - _A_K) * np.exp(-(e / _RE_K))
    return np.sqrt(rel_density)


def acuity_noise_factor(ecc_deg: ArrayLike, delta: float | FloatArray = _ACUITY_DELTA) -> FloatArray:
    """Factor multiplying the eq. (1) sd at eccentricity ``ecc_deg``: 1/alpha + delta (eq. 2).

    About 1 at the fovea, 7.8 at 10 deg, 85 at 90 deg.
    """
    return ONE / watson_relative_acuity(ecc_deg) + delta


def eccentricity_deg(eye_x: ArrayLike, eye_y: ArrayLike, gaze_heading: ArrayLike,
                     target_x: ArrayLike, target_y: ArrayLike) -> FloatArray:
    """Absolute angle (deg, in [0, 180]) between the gaze direction and the eye->target line.

    ``gaze_heading`` (rad) is measured from +y, positive towards +x (world frame,
    i.e. body heading plus gaze-in-body angle). The target's bearing in the same
    convention is atan2(dx, dy); the eccentricity is the wrapped difference. (A
    target at the eye position has bearing 0, so its eccentricity is |gaze|.)
    """
    bearing = np.arctan2(np.subtract(target_x, eye_x), np.subtract(target_y, eye_y))
    diff = (bearing - gaze_heading + PI) % TWO_PI - PI
    return np.degrees(np.abs(diff))


def fixation_gaze(eye_x: float, eye_y: float, heading: float, target_x: float, target_y: float,
                  gaze_max: float) -> float:
    """Gaze (rad, relative to the body) of a look at the target: its bearing minus the body
    heading, wrapped, clipped to ``[-gaze_max, gaze_max]``. Within reach the eccentricity
    of the target is then 0; behind the reach it is what the clip leaves.

    Why: a pedestrian about to cross has been looking at the approaching vehicle, so the
    initial belief is that of a fixation on it (docs/environment.md "Initial belief")."""
    bearing = math.atan2(target_x - eye_x, target_y - eye_y)
    rel = (bearing - heading + math.pi) % (2 * math.pi) - math.pi
    return float(min(max(rel, -gaze_max), gaze_max))
