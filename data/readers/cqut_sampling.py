"""The time axis of a CQUT-PVI event: its sampling interval estimated from
displacement / speed (the files have no time column), the check for position
outliers, and the resampling of both tracks to ``DT`` = 0.1 s.

The interval is the median of displacement / speed over moving steps, snapped to one
of ``CANDIDATE_INTERVALS_S`` (1, 3 or 6 video frames at 30 fps); an estimate near none
of them, pedestrian and vehicle disagreeing, or widely scattered ratios leave it
unknown (the event is dropped). A step whose displacement the recorded speeds cannot
explain is a position outlier (``find_jump``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.ndimage import uniform_filter1d

from data.canonical.load import MAX_SPEED
from data.extraction.tracks import Track

DT = 0.1  # s, resampled step
VIDEO_FPS = 30.0  # frames per second of the drone video (upstream README)
CANDIDATE_INTERVALS_S = (1 / 30, 0.1, 0.2)  # s: 1, 3 and 6 video frames
SNAP_TOLERANCE = 0.15  # relative distance of the estimate to a candidate interval
MAX_RATIO_SPREAD = 0.5  # interquartile range / median of the per-step interval estimates
PED_MOVING_SPEED = 0.3  # m/s: steps slower than this carry no interval information
VEH_MOVING_SPEED = 1.0  # m/s
MIN_MOVING_STEPS = 5  # pooled over both agents
JUMP_FACTOR = 3.0  # a step may cover at most this times the faster recorded speed ...
JUMP_SLACK = 2.0  # ... plus this (m/s); the speed cells are noisy (and capped at 3.5 m/s for
# pedestrians), so only a displacement far beyond them is a position outlier


class Interval(NamedTuple):
    estimate: float  # s, median displacement / speed (NaN when unknown)
    snapped: float | None  # s, the candidate interval, or None when dropped
    reason: str | None  # drop reason, or None


def _step_ratios(x: np.ndarray, y: np.ndarray, v: np.ndarray, v_min: float) -> np.ndarray:
    d = np.hypot(np.diff(x), np.diff(y))
    vm = 0.5 * (v[1:] + v[:-1])
    ok = vm >= v_min
    return d[ok] / vm[ok]


def _snap(est: float, candidates: Sequence[float], tol: float) -> float | None:
    near = [c for c in candidates if abs(est / c - 1.0) <= tol]
    return near[0] if len(near) == 1 else None


def estimate_interval(
    cells: dict[str, np.ndarray],
    candidates: Sequence[float] = CANDIDATE_INTERVALS_S,
    tol: float = SNAP_TOLERANCE,
) -> Interval:
    """Sampling interval of one event (see the module docstring)."""
    rp = _step_ratios(cells["ped_x"], cells["ped_y"], cells["ped_speed"], PED_MOVING_SPEED)
    rv = _step_ratios(cells["veh_x"], cells["veh_y"], cells["veh_speed"], VEH_MOVING_SPEED)
    pooled = np.r_[rp, rv]
    if len(pooled) < MIN_MOVING_STEPS:
        return Interval(math.nan, None, "interval_unknown")
    est = float(np.median(pooled))
    snapped = _snap(est, candidates, tol)
    if snapped is None:
        return Interval(est, None, "interval_ambiguous")
    q1, q3 = np.percentile(pooled, [25, 75])
    if (q3 - q1) / est > MAX_RATIO_SPREAD:
        return Interval(est, None, "interval_inconsistent")
    for r in (rp, rv):
        if len(r) >= 3 and _snap(float(np.median(r)), candidates, tol) != snapped:
            return Interval(est, None, "interval_inconsistent")
    return Interval(est, snapped, None)


def find_jump(cells: dict[str, np.ndarray], dt: float) -> tuple[str, int] | None:
    """(agent, step index) of the first step the recorded speeds cannot explain."""
    for agent in ("ped", "veh"):
        x, y, v = cells[f"{agent}_x"], cells[f"{agent}_y"], cells[f"{agent}_speed"]
        implied = np.hypot(np.diff(x), np.diff(y)) / dt  # m/s
        allowed = JUMP_FACTOR * np.maximum(v[1:], v[:-1]) + JUMP_SLACK
        bad = np.flatnonzero((implied > allowed) | (implied > MAX_SPEED))
        if len(bad):
            return agent, int(bad[0])
    return None


def _headings(x: np.ndarray, y: np.ndarray, v: np.ndarray, v_min: float,
              default: float) -> np.ndarray:
    """Direction of motion (rad, math convention) from central position differences;
    held from the nearest moving sample while the agent stands still."""
    gx, gy = np.gradient(x), np.gradient(y)
    moving = (v >= v_min) & (np.hypot(gx, gy) > 1e-9)
    if not moving.any():
        return np.full(len(x), default)
    h = np.arctan2(gy, gx)
    idx = np.flatnonzero(moving)
    nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(x))), 0, len(idx) - 1)]
    prev = idx[np.clip(np.searchsorted(idx, np.arange(len(x))) - 1, 0, len(idx) - 1)]
    pick = np.where(np.abs(prev - np.arange(len(x))) <= np.abs(nearest - np.arange(len(x))),
                    prev, nearest)
    return h[pick]


def resample(cells: dict[str, np.ndarray], dt_raw: float, dt: float = DT,
             ped_default_heading: float = 0.0) -> tuple[np.ndarray, dict[str, Track]]:
    """Tracks of both agents on ``t = k * dt`` (event time, first row at t = 0), by
    linear interpolation; raw series finer than ``dt`` are box-averaged over ``dt`` first."""
    n = len(cells["ped_x"])
    t_raw = np.arange(n) * dt_raw
    k = np.arange(0, int(math.floor(t_raw[-1] / dt + 1e-9)) + 1)
    tk = k * dt
    width = int(round(dt / dt_raw))  # raw samples per output step
    tracks = {}
    for agent, v_min, default in (("ped", PED_MOVING_SPEED, ped_default_heading),
                                  ("veh", VEH_MOVING_SPEED, 0.0)):
        x, y, v = cells[f"{agent}_x"], cells[f"{agent}_y"], cells[f"{agent}_speed"]
        if width > 1:  # finer than dt (1/30 s events): average over one output step first,
            # so that frame-to-frame noise is not sampled into the 0.1 s series
            x, y, v = (uniform_filter1d(a, width, mode="nearest") for a in (x, y, v))
        h = _headings(x, y, v, v_min, default)
        hx, hy = np.interp(tk, t_raw, np.cos(h)), np.interp(tk, t_raw, np.sin(h))
        tracks[agent] = Track(agent, 0, k, np.interp(tk, t_raw, x), np.interp(tk, t_raw, y),
                              np.interp(tk, t_raw, v), np.arctan2(hy, hx))
    return tk, tracks
