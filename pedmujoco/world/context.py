"""Context road users of one episode on the simulator's time grid: ``ContextReplay``.

Why its own record: the other pedestrians and vehicles of a clip (issue 31) are replayed, not
simulated: they follow their logged paths whatever the agents do, and vanish where their log
ends. The simulator only needs, per track, its kind and, per control step ``k`` (time
``k * dt``), its position, velocity, heading and whether it exists. This module turns logged
samples (the columns of ``data.canonical.context.ContextTracks``, which this layer may not
import) into that grid by linear interpolation, and checks arrays made by hand (tests,
benchmarks, a data layer that grids them itself). docs/environment.md "Context road users".
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

KIND_PED, KIND_VEH = 0, 1
"""Kind codes, the indices into ``data.canonical.context.KINDS = ("ped", "veh")``."""
CONTEXT_MAX_GAP_S = 1.0  # s: a track missing for longer than this is absent in the gap
_T_TOL_S = 1e-6  # s: the canonical writer rounds times to 1e-6 s


class ContextReplay(NamedTuple):
    """M replayed road users over T control steps (step ``k`` at ``t = k * dt``), step-major
    (one row per step, as the simulator reads them: a reset copies contiguous blocks)."""

    kind: np.ndarray  # (M,) int8, KIND_PED or KIND_VEH
    pos: np.ndarray  # (T, M, 2) m, crossing frame (x, y)
    vel: np.ndarray  # (T, M, 2) m/s, along +x, +y
    heading: np.ndarray  # (T, M) rad, math convention (from +x, counter-clockwise)
    valid: np.ndarray  # (T, M) bool: the track exists at that step (False: it has vanished)

    @property
    def n_tracks(self) -> int:
        return len(self.kind)

    @property
    def n_peds(self) -> int:
        """The number of pedestrian tracks (the driver perceives those; ``draw_episode``'s
        ``n_context_peds``)."""
        return int(np.count_nonzero(self.kind == KIND_PED))

    @property
    def n_steps(self) -> int:
        """T, the number of grid times (steps 0..T-1)."""
        return self.valid.shape[0]

    @classmethod
    def empty(cls, n_steps: int) -> ContextReplay:
        """No other road user."""
        return cls(np.zeros(0, np.int8), np.zeros((n_steps, 0, 2)), np.zeros((n_steps, 0, 2)),
                   np.zeros((n_steps, 0)), np.zeros((n_steps, 0), dtype=bool))

    @classmethod
    def make(cls, kind: npt.ArrayLike, pos: npt.ArrayLike, dt: float, valid: npt.ArrayLike | None = None,
             vel: npt.ArrayLike | None = None, heading: npt.ArrayLike | None = None) -> ContextReplay:
        """A checked replay from arrays on the grid ``k * dt`` (s); ``valid`` defaults to
        everywhere, ``vel`` to the positions' forward differences over ``dt`` (the last step
        repeated), ``heading`` to the velocity's direction (0 where the track stands still)."""
        k = np.asarray(kind, dtype=np.int8).reshape(-1)
        p = np.asarray(pos, dtype=float)
        if p.ndim != 3 or p.shape[1] != len(k) or p.shape[2] != 2:
            raise ValueError(f"context: pos must be (T, M, 2) with M = {len(k)}, got {p.shape}")
        shape = p.shape[:2]
        ok = np.ones(shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        if vel is None:
            v = np.zeros_like(p)
            if shape[0] > 1:
                v[:-1] = np.diff(p, axis=0) / dt
                v[-1] = v[-2]
            vel = v
        v = np.asarray(vel, dtype=float)
        h = np.arctan2(v[..., 1], v[..., 0]) if heading is None else np.asarray(heading, dtype=float)
        out = cls(k, p, v, h, ok)
        out.check()
        return out

    def at_steps(self, steps: npt.ArrayLike) -> ContextReplay:
        """The rows of control steps ``steps`` (one per row of the result, in order); a step
        past the replay's end is absent (valid False, position 0). An episode's trace keeps
        its context so, one row per recorded state (``pedmujoco.views.trace``)."""
        s = np.asarray(steps, dtype=np.int64).reshape(-1)
        if not self.n_steps:  # nothing logged: every track absent everywhere
            m = self.n_tracks
            return ContextReplay(self.kind.copy(), np.zeros((len(s), m, 2)), np.zeros((len(s), m, 2)),
                                 np.zeros((len(s), m)), np.zeros((len(s), m), dtype=bool))
        inside = (s >= 0) & (s < self.n_steps)
        rows = np.where(inside, s, 0)
        keep = inside[:, None]
        return ContextReplay(self.kind.copy(), np.where(keep[..., None], self.pos[rows], 0.0),
                             np.where(keep[..., None], self.vel[rows], 0.0),
                             np.where(keep, self.heading[rows], 0.0), self.valid[rows] & keep)

    def check(self) -> None:
        """Shapes agree, kinds are known, valid positions are finite."""
        t, m = self.valid.shape
        for name, a, shape in (("kind", self.kind, (m,)), ("pos", self.pos, (t, m, 2)),
                               ("vel", self.vel, (t, m, 2)), ("heading", self.heading, (t, m))):
            if a.shape != shape:
                raise ValueError(f"context: {name} has shape {a.shape}, expected {shape}")
        if m and not np.isin(self.kind, (KIND_PED, KIND_VEH)).all():
            raise ValueError(f"context: kind codes must be {KIND_PED} (ped) or {KIND_VEH} (veh)")
        if not (np.isfinite(self.pos[self.valid]).all() and np.isfinite(self.vel[self.valid]).all()):
            raise ValueError("context: NaN or inf in a valid sample")


def replay_from_samples(track_id: npt.ArrayLike, kind: npt.ArrayLike, t: npt.ArrayLike,
                        x: npt.ArrayLike, y: npt.ArrayLike, speed: npt.ArrayLike,
                        heading: npt.ArrayLike, dt: float, n_steps: int,
                        max_gap: float = CONTEXT_MAX_GAP_S) -> ContextReplay:
    """Logged samples -> a replay on the grid ``k * dt``, ``k = 0 .. n_steps - 1``.

    The arguments are ``ContextTracks``' columns (one row per track and sample, a track's rows
    contiguous with ``t`` increasing, s; ``heading`` math convention, rad). Position,
    velocity (from speed and heading) and the unwrapped heading are interpolated linearly
    between a track's samples; a grid time is valid where it lies on a sample or between two
    samples at most ``max_gap`` (s) apart, so a track appears where its log starts and
    vanishes where it ends (or in a longer gap). On the canonical 0.1 s grid with ``dt = 0.1``
    the grid times are the samples and nothing is interpolated.
    """
    tid, kd = np.asarray(track_id, np.int64), np.asarray(kind, np.int8)
    cols = [np.asarray(a, dtype=float) for a in (t, x, y, speed, heading)]
    n = len(tid)
    if not n:
        return ContextReplay.empty(n_steps)
    starts = np.r_[0, np.flatnonzero((np.diff(tid) != 0) | (np.diff(kd) != 0)) + 1]
    ends = np.r_[starts[1:], n]
    m = len(starts)
    grid = np.arange(n_steps) * float(dt)
    pos, vel = np.zeros((n_steps, m, 2)), np.zeros((n_steps, m, 2))
    head, valid = np.zeros((n_steps, m)), np.zeros((n_steps, m), dtype=bool)
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        tt, xx, yy, ss, hh = (c[a:b] for c in cols)
        valid[:, j] = _present(tt, grid, max_gap)
        hu = np.unwrap(hh)
        for dst, values in ((pos[:, j, 0], xx), (pos[:, j, 1], yy), (vel[:, j, 0], ss * np.cos(hh)),
                            (vel[:, j, 1], ss * np.sin(hh)), (head[:, j], hu)):
            dst[:] = np.interp(grid, tt, values)
    out = ContextReplay(kd[starts], pos, vel, head, valid)
    out.check()
    return out


def _present(tt: np.ndarray, grid: np.ndarray, max_gap: float) -> np.ndarray:
    """Grid times on a sample of ``tt`` or between two samples at most ``max_gap`` apart."""
    on_sample = np.abs(tt[np.clip(np.searchsorted(tt, grid), 0, len(tt) - 1)] - grid) <= _T_TOL_S
    on_sample |= np.abs(tt[np.clip(np.searchsorted(tt, grid) - 1, 0, len(tt) - 1)] - grid) <= _T_TOL_S
    if len(tt) < 2:
        return on_sample
    j = np.clip(np.searchsorted(tt, grid, side="right") - 1, 0, len(tt) - 2)
    inside = (grid >= tt[0]) & (grid <= tt[-1]) & (tt[j + 1] - tt[j] <= max_gap + _T_TOL_S)
    return on_sample | inside
