"""Per-time-step behavioural features (paper, "Fitting of non-policy parameters").

One function, :func:`compute_features`, turns a batch of trajectories into the
features the realism metrics score. It is the *same* code for real pairs and for
simulated rollouts, so a difference in a feature is a difference in behaviour, not
in how it was measured: speeds come from each agent's speed column, accelerations
and angular rates from finite differences of those columns at the common ``dt``.

Trajectories are batched as :class:`States`: arrays of shape (M, T) in the crossing
frame (docs/design.md "Frame"), each row valid for its first ``length[m]`` samples and
NaN after, so that pairs of different durations share one array. Features are NaN
where undefined; metrics drop NaNs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

FEATURES: tuple[str, ...] = (
    "ped_speed",  # m/s
    "ped_accel",  # m/s^2, d(speed)/dt
    "veh_speed",  # m/s
    "veh_accel",  # m/s^2, d(speed)/dt, signed along the direction of travel
    "ped_angular_velocity",  # rad/s, d(heading)/dt
    "ped_angular_accel",  # rad/s^2
    "distance",  # m, between the agents' centres
    "ped_x",  # m
    "veh_x",  # m, vehicle centre
    "ped_y",  # m
    "ped_heading",  # rad, from +y, positive towards +x
    "pet",  # s, projected PET; > 0 when the pedestrian crosses first
)
"""The paper's behavioural metrics, in table order."""

KEY_FEATURES: tuple[str, ...] = ("ped_speed", "veh_speed", "distance", "pet")
"""The four metrics of the paper's distribution figure."""

PET_CLIP_S = 15.0  # s; projected PET is clipped to +-this (see projected_pet)
_MOVING_EPS = 1e-3  # m/s; slower than this counts as not approaching the conflict point


class States(NamedTuple):
    """Batched trajectories of both agents, crossing frame, arrays (M, T), NaN-padded."""

    dt: float  # s, sampling step
    length: np.ndarray  # (M,) int, valid samples per row
    ped_x: np.ndarray  # m
    ped_y: np.ndarray  # m
    ped_speed: np.ndarray  # m/s
    ped_heading: np.ndarray  # rad, from +y, positive towards +x
    veh_x: np.ndarray  # m, vehicle centre
    veh_y: np.ndarray  # m, lateral offset from the lane centre
    veh_speed: np.ndarray  # m/s, towards -x

    @property
    def shape(self) -> tuple[int, int]:
        return self.ped_x.shape  # type: ignore[return-value]

    def valid(self) -> np.ndarray:
        """(M, T) bool: the sample exists."""
        m, t = self.shape
        return np.arange(t)[None, :] < self.length[:, None]

    def take(self, rows: np.ndarray) -> States:
        """A subset of rows (e.g. one segment's rollouts)."""
        rows = np.asarray(rows)
        return States(self.dt, self.length[rows], *(getattr(self, f)[rows] for f in _ARRAYS))


_ARRAYS = ("ped_x", "ped_y", "ped_speed", "ped_heading", "veh_x", "veh_y", "veh_speed")


def states_from_pairs(pairs: Sequence[object]) -> States:
    """Stack canonical pairs (``data.canonical.load.Pair``: same field names) into States.

    Raises a ValueError naming the pair when the pairs' ``dt`` differ.
    """
    if not pairs:
        raise ValueError("states_from_pairs: no pairs given")
    dt = float(pairs[0].dt)  # type: ignore[attr-defined]
    for p in pairs:
        if abs(float(p.dt) - dt) > 1e-9:  # type: ignore[attr-defined]
            raise ValueError(f"pair {p.pair_id}: dt {p.dt} s differs from {dt} s")  # type: ignore[attr-defined]
    lengths = np.array([len(p.t) for p in pairs], dtype=np.int64)  # type: ignore[attr-defined]
    t = int(lengths.max())
    cols = {}
    for f in _ARRAYS:
        a = np.full((len(pairs), t), np.nan)
        for i, p in enumerate(pairs):
            a[i, : lengths[i]] = getattr(p, f)
        cols[f] = a
    return States(dt, lengths, **cols)


def time_derivative(a: np.ndarray, length: np.ndarray, dt: float) -> np.ndarray:
    """d/dt along axis 1: central differences inside, one-sided at both ends of each
    row's valid part (as ``np.gradient`` with edge_order=1 on a full row). NaN where a
    row has fewer than 2 samples or beyond its length."""
    m, t = a.shape
    out = np.full((m, t), np.nan)
    if t < 2:
        return out
    fwd = (a[:, 1:] - a[:, :-1]) / dt
    out[:, 0] = fwd[:, 0]
    if t > 2:
        out[:, 1:-1] = (a[:, 2:] - a[:, :-2]) / (2 * dt)
    out[:, -1] = fwd[:, -1]
    rows = np.nonzero((length >= 2) & (length < t))[0]
    last = length[rows] - 1
    out[rows, last] = (a[rows, last] - a[rows, last - 1]) / dt
    out[np.arange(t)[None, :] >= length[:, None]] = np.nan
    return out


def _time_to_pass(pos: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Time (s) until ``pos`` (m, positive before the conflict point) reaches 0 when it
    falls at ``rate`` (m/s, positive = approaching). Negative once passed (extrapolated
    back along the current velocity); +inf before the point without approaching;
    -inf past it without moving."""
    moving = rate > _MOVING_EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = np.where(moving, pos / np.where(moving, rate, 1.0), np.where(pos > 0, np.inf, -np.inf))
    return np.where(np.isnan(pos) | np.isnan(rate), np.nan, tt)


def projected_pet(ped_y: np.ndarray, ped_speed: np.ndarray, ped_heading: np.ndarray,
                  veh_x: np.ndarray, veh_speed: np.ndarray, clip_s: float = PET_CLIP_S) -> np.ndarray:
    """Projected post-encroachment time (paper, after Lin et al. 2024), s.

    Both agents are extrapolated at their current velocity: the pedestrian passes the
    crossing point's y (y = 0) after ``t_ped = -y / v_y`` with ``v_y = v cos(theta)``;
    the vehicle passes its x (x = 0) after ``t_veh = x / v``. PET = t_veh - t_ped, so
    it is positive when the pedestrian crosses first. An agent that does not approach
    the point never reaches it (inf); the result is clipped to +-``clip_s`` so that a
    standing agent still scores as "far from a conflict". NaN only when both are inf
    with the same sign (neither will ever pass, or both passed long ago).
    """
    t_ped = _time_to_pass(-ped_y, ped_speed * np.cos(ped_heading))
    t_veh = _time_to_pass(veh_x, veh_speed)
    with np.errstate(invalid="ignore"):
        pet = t_veh - t_ped
    return np.clip(pet, -clip_s, clip_s)


def compute_features(s: States) -> dict[str, np.ndarray]:
    """All :data:`FEATURES` as (M, T) arrays, NaN where undefined or padded."""
    heading = np.where(np.isnan(s.ped_heading), 0.0, s.ped_heading)
    heading = np.unwrap(heading, axis=1)
    heading = np.where(s.valid(), heading, np.nan)
    ped_omega = time_derivative(heading, s.length, s.dt)
    return {
        "ped_speed": s.ped_speed,
        "ped_accel": time_derivative(s.ped_speed, s.length, s.dt),
        "veh_speed": s.veh_speed,
        "veh_accel": time_derivative(s.veh_speed, s.length, s.dt),
        "ped_angular_velocity": ped_omega,
        "ped_angular_accel": time_derivative(ped_omega, s.length, s.dt),
        "distance": np.hypot(s.ped_x - s.veh_x, s.ped_y - s.veh_y),
        "ped_x": s.ped_x,
        "veh_x": s.veh_x,
        "ped_y": s.ped_y,
        "ped_heading": s.ped_heading,
        "pet": projected_pet(s.ped_y, s.ped_speed, s.ped_heading, s.veh_x, s.veh_speed),
    }
