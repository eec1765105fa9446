"""Reader for the public CQUT-PVI data (``../shared/data/cqut``; see its README).

One event = one pedestrian and one right-turning vehicle, recorded by a hovering
drone. The upstream files (``CP1.txt``, ``CP2.txt``, ``NCP1.txt``, ``NCP2.txt``,
``*_v2.txt``) share one layout: tab-separated, no header, 16 cells per row (the
last 3 empty), no time column. Why each step:

- the structure (cell count, integer event ids, contiguous events) is checked and a
  break stops the reader with the file, row and column, because it means the file
  is not in this layout at all;
- a defective *value* in a cell the reader uses (empty, ``#DIV/0!``, inf, a speed
  above 60 m/s, a negative speed) drops that event only, with a count and the
  first location, because the upstream files hold such cells and the other events
  are good;
- there is no time column, so the sampling interval is estimated per event as the
  median of displacement / speed over moving steps, and snapped to one of
  ``CANDIDATE_INTERVALS_S`` (1, 3 or 6 video frames at 30 fps); an estimate near
  none of them, or pedestrian and vehicle disagreeing, or widely scattered ratios,
  drops the event; a step whose displacement the recorded speeds cannot explain
  (a position outlier) drops it too;
- the crossing frame is built from the vehicle's path near the conflict point (where
  the pedestrian's path meets the vehicle's): a straight line fitted to the
  vehicle's path within ``FIT_HALF_LENGTH_M`` of arc length of that point is the
  lane centre; events whose path turns by more than ``MAX_HEADING_CHANGE_DEG`` over
  that stretch are too curved for a straight approach and are dropped. A vehicle
  track that ends before the pedestrian's path (it stopped, or left the view) is
  continued straight for at most ``MAX_EXTRAPOLATION_M`` to find the conflict point;
- tracks are resampled to 0.1 s (linear interpolation on one event-wide grid), and
  the site geometry is estimated from all kept events (see ``estimate_site``).

Matching is one-to-one by construction (one pedestrian, one vehicle per event).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.ndimage import uniform_filter1d

from data.canonical import MAX_SPEED, DataFormatError
from data.extract import Clip, FrameMap, Track
from pedmujoco.geometry import SiteGeometry

DT = 0.1  # s, resampled step
PROJECT_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = PROJECT_ROOT / ".." / "shared" / "data" / "cqut"
ENV_VAR = "PEDMUJOCO_CQUT"
FILE_GLOB = "*.txt"
N_CELLS = 13  # cells holding data; any further cells must be empty
COLUMNS = (
    "event", "ped_x", "ped_y", "ped_speed", "ped_accel", "ped_wait",
    "veh_x", "veh_y", "veh_speed", "veh_accel", "veh_wait", "distance", "pet",
)
USED_COLUMNS = ("ped_x", "ped_y", "ped_speed", "veh_x", "veh_y", "veh_speed")
SPEED_COLUMNS = ("ped_speed", "veh_speed")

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
FIT_HALF_LENGTH_M = 8.0  # m of vehicle path either side of the conflict point for the line fit
MIN_FIT_LENGTH_M = 4.0  # m of path needed in that stretch
MAX_HEADING_CHANGE_DEG = 20.0  # deg over that stretch (16 m: a turn radius above ~46 m)
MAX_EXTRAPOLATION_M = 10.0  # m the vehicle's path may be continued straight to meet the ped's
VEHICLE_WIDTH_M = 1.8  # m, DESIGN.md section 1, added to the spread of vehicle centres
MIN_CROSSING_WIDTH_M = 2.0  # m, floor for the estimated crossing extent
SECTION_HALF_LENGTH_M = 10.0  # m either side of the site centre, across the road
SPREAD_PERCENTILES = (5.0, 95.0)  # robust extent of a spread of positions

DROP_REASONS = (
    "bad_cell", "speed_above_60", "interval_unknown", "interval_ambiguous",
    "interval_inconsistent", "position_jump", "no_conflict", "short_path", "curved_path",
)


def resolve_root(root: str | os.PathLike[str] | None = None) -> Path:
    """``root`` if given, else ``$PEDMUJOCO_CQUT``, else ``../shared/data/cqut``.
    ``root`` may be this folder or the upstream ``CQUT-PVI/`` folder (any ``*.txt``)."""
    if root is None:
        root = os.environ.get(ENV_VAR) or DEFAULT_ROOT
    p = Path(root)
    if not p.is_dir() or not data_files(p):
        raise FileNotFoundError(f"{p}: no CQUT-PVI data here (expected {FILE_GLOB} event files)")
    return p.resolve()


def data_files(root: Path) -> list[Path]:
    """The event files of a CQUT folder (README and licence excluded). Where both
    ``X.txt`` and ``X_v2.txt`` exist only ``X_v2.txt`` is read: the upstream
    repository's revision of the same recording, which would otherwise count its
    events twice (see ``superseded_files``)."""
    files = sorted(f for f in root.glob(FILE_GLOB)
                   if f.is_file() and f.name.upper() not in ("README.TXT", "LICENSE.TXT"))
    gone = set(superseded_files(files))
    return [f for f in files if f not in gone]


def superseded_files(files: Sequence[Path]) -> list[Path]:
    """``X.txt`` of every ``X_v2.txt`` present."""
    names = {f.name.lower() for f in files}
    return [f for f in files if f"{f.stem.lower()}_v2{f.suffix.lower()}" in names]


# --------------------------------------------------------------------------- raw reading


class RawEvent(NamedTuple):
    """One event's rows as read: columns ``COLUMNS[1:]`` (NaN where a cell is bad)."""

    file: str
    event: int
    first_row: int  # 1-based line number of the event's first row
    cells: dict[str, np.ndarray]
    defect: tuple[str, str] | None  # (drop reason, "file: row R, column 'c': ...") or None


def _cell(text: str) -> float:
    """A cell's value; NaN for an empty cell, a spreadsheet error or any non-number."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_file(path: Path) -> list[RawEvent]:
    """All events of one CQUT file. Structural problems raise DataFormatError
    (file, row, column); bad values in used cells mark the event's ``defect``."""
    name = str(path)
    rows: dict[int, list[list[float]]] = {}
    first_row: dict[int, int] = {}
    defect: dict[int, tuple[str, str]] = {}
    last: int | None = None
    with open(path, encoding="utf-8-sig", newline="") as f:
        for row_no, line in enumerate(f, start=1):
            line = line.rstrip("\r\n")
            if not line.strip():
                continue
            rec = line.split("\t")
            if len(rec) < N_CELLS:
                raise DataFormatError(
                    f"{name}: row {row_no}: {len(rec)} cells, expected {N_CELLS} (16 with the "
                    "empty tail)"
                )
            extra = [i for i, c in enumerate(rec[N_CELLS:], start=N_CELLS) if c.strip()]
            if extra:
                raise DataFormatError(
                    f"{name}: row {row_no}, column {extra[0]}: cell beyond the {N_CELLS} data "
                    f"cells is not empty: {rec[extra[0]]!r}"
                )
            try:
                ev = int(float(rec[0]))
            except (ValueError, OverflowError):  # OverflowError: "inf"
                raise DataFormatError(
                    f"{name}: row {row_no}, column 'event': not an event id: {rec[0]!r}"
                ) from None
            if ev != float(rec[0]):
                raise DataFormatError(
                    f"{name}: row {row_no}, column 'event': not an integer: {rec[0]!r}"
                )
            if ev != last:
                if ev in rows:
                    raise DataFormatError(
                        f"{name}: row {row_no}, column 'event': rows of event {ev} are not "
                        "contiguous"
                    )
                rows[ev], first_row[ev] = [], row_no
                last = ev
            vals = [_cell(c) for c in rec[1:N_CELLS]]
            if ev not in defect:
                for c, text, v in zip(COLUMNS[1:], rec[1:N_CELLS], vals, strict=True):
                    if c not in USED_COLUMNS:
                        continue
                    where = f"{name}: row {row_no}, column {c!r}"
                    if not math.isfinite(v):
                        defect[ev] = ("bad_cell", f"{where}: not a finite number: {text!r}")
                        break
                    if c in SPEED_COLUMNS and v > MAX_SPEED:
                        defect[ev] = ("speed_above_60", f"{where}: speed {v} m/s > {MAX_SPEED}")
                        break
                    if c in SPEED_COLUMNS and v < 0:
                        defect[ev] = ("bad_cell", f"{where}: negative speed {v}")
                        break
            rows[ev].append(vals)
    if not rows:
        raise DataFormatError(f"{name}: no rows")
    out = []
    for ev, r in rows.items():
        a = np.asarray(r, dtype=float)
        cells = {c: a[:, i] for i, c in enumerate(COLUMNS[1:])}
        out.append(RawEvent(name, ev, first_row[ev], cells, defect.get(ev)))
    return out


# --------------------------------------------------------------------------- sampling interval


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


# --------------------------------------------------------------------------- crossing frame


def _arc_length(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]


def _intersections(p: np.ndarray, q: np.ndarray, p_ray: bool = False,
                   q_ray: bool = False) -> list[tuple[float, float]]:
    """Crossings of polylines ``p`` and ``q`` (arrays (n, 2)) as (u, w): fractional
    segment indices along each. A "ray" is a 2-point polyline unbounded beyond its
    first point (its fraction may exceed 1)."""
    p0, r = p[:-1], np.diff(p, axis=0)  # (m, 2)
    q0, s = q[:-1], np.diff(q, axis=0)  # (n, 2)
    qp = q0[None, :, :] - p0[:, None, :]  # (m, n, 2)
    den = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / den
        w = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / den
    ok = np.isfinite(t) & np.isfinite(w) & (t >= 0) & (w >= 0)
    if not p_ray:
        ok &= t <= 1
    if not q_ray:
        ok &= w <= 1
    i, j = np.nonzero(ok)
    return sorted((float(a + t[a, b]), float(b + w[a, b])) for a, b in zip(i, j, strict=True))


def _chord_angle(pts: np.ndarray) -> float:
    d = pts[-1] - pts[0]
    return math.atan2(d[1], d[0])


class EventFrame(NamedTuple):
    fmap: FrameMap
    conflict: tuple[float, float]  # m, site frame
    direction: tuple[float, float]  # unit vector of the vehicle's travel at the conflict point
    heading_change_deg: float  # over the fitted stretch of the vehicle's path
    deviation_m: float  # largest distance of the fitted stretch from its line
    extrapolated_m: float  # how far beyond the vehicle's last sample the conflict point lies


def conflict_point(ped: np.ndarray, veh: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Where the pedestrian's path meets the vehicle's (site frame) and its arc length
    along the vehicle's path. Tried in order: the two paths as recorded; the vehicle's
    path continued straight beyond its last sample (a vehicle that stops before the
    crossing, or whose track ends there); the pedestrian's overall line continued
    (a pedestrian who waits before the vehicle's path). None if none meets."""
    arc = _arc_length(veh[:, 0], veh[:, 1])
    hits = _intersections(ped, veh)
    if hits:
        w = hits[0][1]
        j = min(int(w), len(veh) - 2)
        f = w - j
        return veh[j] + f * (veh[j + 1] - veh[j]), float(arc[j] + f * (arc[j + 1] - arc[j]))
    tail = veh[arc >= arc[-1] - FIT_HALF_LENGTH_M]
    if len(tail) >= 2 and np.hypot(*(tail[-1] - tail[0])) > 1e-6:
        d = (tail[-1] - tail[0]) / np.hypot(*(tail[-1] - tail[0]))
        ray = np.array([veh[-1], veh[-1] + d])
        for p, p_ray in ((ped, False), (ped[[0, -1]], True)):
            if p_ray and np.hypot(*(p[1] - p[0])) < 1e-6:
                continue
            hits = _intersections(p, ray, p_ray=p_ray, q_ray=True)
            if hits and hits[0][1] <= MAX_EXTRAPOLATION_M:
                w = hits[0][1]
                return veh[-1] + w * d, float(arc[-1] + w)
    if np.hypot(*(ped[-1] - ped[0])) > 1e-6:
        hits = _intersections(ped[[0, -1]], veh, p_ray=True)
        if hits:
            w = hits[0][1]
            j = min(int(w), len(veh) - 2)
            f = w - j
            return veh[j] + f * (veh[j + 1] - veh[j]), float(arc[j] + f * (arc[j + 1] - arc[j]))
    return None


def event_frame(cells: dict[str, np.ndarray]) -> tuple[EventFrame | None, str | None]:
    """Crossing frame of one event from the vehicle's path near the conflict point,
    or (None, drop reason)."""
    ped = np.c_[cells["ped_x"], cells["ped_y"]]
    veh = np.c_[cells["veh_x"], cells["veh_y"]]
    veh = veh[np.r_[True, np.hypot(*np.diff(veh, axis=0).T) > 1e-9]]
    if len(veh) < 2 or len(ped) < 2:
        return None, "short_path"
    got = conflict_point(ped, veh)
    if got is None:
        return None, "no_conflict"
    c, s_c = got
    arc = _arc_length(veh[:, 0], veh[:, 1])
    s_ref = min(s_c, float(arc[-1]))
    sel = np.abs(arc - s_ref) <= FIT_HALF_LENGTH_M
    if sel.sum() < 3 or np.ptp(arc[sel]) < MIN_FIT_LENGTH_M:
        return None, "short_path"
    pts = veh[sel]
    mid = np.searchsorted(arc[sel], 0.5 * (arc[sel][0] + arc[sel][-1]))
    turn = _chord_angle(pts[mid:]) - _chord_angle(pts[: mid + 1])
    turn_deg = abs(math.degrees(math.remainder(turn, 2 * math.pi)))
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    d = vt[0]
    if d @ (pts[-1] - pts[0]) < 0:
        d = -d
    normal = np.array([-d[1], d[0]])
    deviation = float(np.max(np.abs((pts - mean) @ normal)))
    if turn_deg > MAX_HEADING_CHANGE_DEG:
        return None, "curved_path"
    origin = mean + d * float((c - mean) @ d)
    ex = -d  # the vehicle drives towards -x
    ey = np.array([-ex[1], ex[0]])
    if (ped[-1] - ped[0]) @ ey < 0:
        ey = -ey  # reflection: the pedestrian crosses towards +y
    fmap = FrameMap((float(origin[0]), float(origin[1])),
                    ((float(ex[0]), float(ex[1])), (float(ey[0]), float(ey[1]))))
    return EventFrame(fmap, (float(c[0]), float(c[1])), (float(d[0]), float(d[1])), turn_deg,
                      deviation, max(0.0, s_c - float(arc[-1]))), None


# --------------------------------------------------------------------------- resampling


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


# --------------------------------------------------------------------------- events and site


@dataclass
class Event:
    """One event that passed every reader check, resampled, with its frame."""

    clip: str
    file: str
    event: int
    dt_raw: float  # s, snapped sampling interval
    dt_estimate: float  # s
    frame: EventFrame
    ped: Track
    veh: Track


@dataclass
class ReadReport:
    """Events read and dropped per reason (first location of each kind kept)."""

    files: list[str] = field(default_factory=list)
    superseded: list[str] = field(default_factory=list)
    events: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    examples: dict[str, str] = field(default_factory=dict)
    intervals: dict[str, int] = field(default_factory=dict)

    def drop(self, reason: str, where: str) -> None:
        self.dropped[reason] += 1
        self.examples.setdefault(reason, where)

    @property
    def kept(self) -> int:
        return self.events - sum(self.dropped.values())

    def stages(self) -> dict[str, int]:
        """Events surviving each reader stage, in order (printed like the pipeline's)."""
        d = self.dropped
        out = {"events": self.events}
        n = self.events - d["bad_cell"] - d["speed_above_60"]
        out["cells_ok"] = n
        n -= d["interval_unknown"] + d["interval_ambiguous"] + d["interval_inconsistent"]
        out["interval_ok"] = n
        n -= d["position_jump"]
        out["no_jumps"] = n
        n -= d["no_conflict"] + d["short_path"]
        out["conflict_found"] = n
        n -= d["curved_path"]
        out["straight"] = n
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"files": self.files, "superseded": self.superseded, "stages": self.stages(),
                "dropped": dict(self.dropped),
                "first_drop_of_each_kind": dict(self.examples),
                "sampling_intervals_s": dict(self.intervals),
                "thresholds": thresholds()}


def thresholds() -> dict[str, Any]:
    """Every reader threshold, for the meta.json provenance."""
    return {
        "candidate_intervals_s": list(CANDIDATE_INTERVALS_S), "snap_tolerance": SNAP_TOLERANCE,
        "max_ratio_spread": MAX_RATIO_SPREAD, "ped_moving_speed": PED_MOVING_SPEED,
        "veh_moving_speed": VEH_MOVING_SPEED, "min_moving_steps": MIN_MOVING_STEPS,
        "jump_factor": JUMP_FACTOR, "jump_slack": JUMP_SLACK,
        "fit_half_length_m": FIT_HALF_LENGTH_M, "min_fit_length_m": MIN_FIT_LENGTH_M,
        "max_heading_change_deg": MAX_HEADING_CHANGE_DEG,
        "max_extrapolation_m": MAX_EXTRAPOLATION_M, "max_speed": MAX_SPEED,
    }


def read_events(root: str | os.PathLike[str] | None = None,
                files: Sequence[Path] | None = None) -> tuple[list[Event], ReadReport]:
    """Every event of every file under the CQUT root that passes the reader's checks."""
    superseded: list[str] = []
    if files is None:
        r = resolve_root(root)
        files = data_files(r)
        superseded = [f.name for f in superseded_files(sorted(r.glob(FILE_GLOB)))]
    rep = ReadReport(files=[Path(f).name for f in files], superseded=superseded)
    out: list[Event] = []
    for path in files:
        stem = Path(path).stem
        for raw in read_file(Path(path)):
            rep.events += 1
            where = f"{raw.file}: event {raw.event} (row {raw.first_row})"
            if raw.defect is not None:
                rep.drop(raw.defect[0], raw.defect[1])
                continue
            iv = estimate_interval(raw.cells)
            if iv.snapped is None:
                assert iv.reason is not None
                rep.drop(iv.reason, f"{where}: interval estimate {iv.estimate:.4f} s")
                continue
            jump = find_jump(raw.cells, iv.snapped)
            if jump is not None:
                rep.drop("position_jump", f"{raw.file}: row {raw.first_row + jump[1] + 1}, "
                         f"columns '{jump[0]}_x', '{jump[0]}_y': step not explained by the speed")
                continue
            frame, reason = event_frame(raw.cells)
            if frame is None:
                assert reason is not None
                rep.drop(reason, where)
                continue
            key = f"{iv.snapped:.4f}"
            rep.intervals[key] = rep.intervals.get(key, 0) + 1
            # a pedestrian who never moves heads across the vehicle's path (+y in the frame)
            ey = frame.fmap.A[1]
            _, tracks = resample(raw.cells, iv.snapped,
                                 ped_default_heading=math.atan2(ey[1], ey[0]))
            clip = f"cqut_{_safe(stem)}_e{raw.event}"
            out.append(Event(clip, Path(raw.file).name, raw.event, iv.snapped, iv.estimate,
                             frame, tracks["ped"]._replace(track_id=raw.event),
                             tracks["veh"]._replace(track_id=raw.event)))
    return out, rep


def _safe(stem: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "_.-" else "-" for ch in stem)


class SiteEstimate(NamedTuple):
    site: SiteGeometry
    basis: dict[str, Any]  # the figures the geometry was derived from (None: no such figure)


def estimate_site(events: Sequence[Event]) -> SiteEstimate:
    """Site geometry from the kept events, in one common site frame: the median
    conflict point and the mean travel direction of the vehicles there.

    - lane width: the 5-95 % range of the vehicles' lateral positions where their paths
      cross the road's cross-section through the median conflict point, plus one
      vehicle width (1.8 m), i.e. the band the vehicles' bodies sweep;
    - crossing width (zebra extent along the road): the 5-95 % range of where the
      pedestrians cross the vehicles' paths, along the road (at least 2 m);
    - kerbs: the slip lane's edges, ``+-lane_width/2`` (pedestrians wait at the lane edge;
      ``basis["ped_wait_y_median"]`` reports where, in the pairs' frames).
    """
    if len(events) < 2:
        raise ValueError(f"site estimate needs at least 2 events, got {len(events)}")
    dirs = np.array([e.frame.direction for e in events])
    mean_dir = dirs.mean(axis=0)
    mean_dir /= np.linalg.norm(mean_dir)
    normal = np.array([-mean_dir[1], mean_dir[0]])
    origins = np.array([e.frame.fmap.origin for e in events])
    centre = np.median(origins, axis=0)
    section = np.array([centre - SECTION_HALF_LENGTH_M * normal,
                        centre + SECTION_HALF_LENGTH_M * normal])
    lat_list = []
    for e in events:  # where each vehicle's path crosses the road's cross-section there
        hits = _intersections(section, np.c_[e.veh.x, e.veh.y])
        if hits:
            lat_list.append((hits[0][0] - 0.5) * 2 * SECTION_HALF_LENGTH_M)
    if len(lat_list) < 2:
        raise ValueError(f"site estimate: only {len(lat_list)} vehicle paths cross the site centre")
    lat = np.asarray(lat_list)
    along = (np.array([e.frame.conflict for e in events]) - centre) @ mean_dir
    lo, hi = SPREAD_PERCENTILES
    lat_range = float(np.diff(np.percentile(lat, [lo, hi]))[0])
    along_range = float(np.diff(np.percentile(along, [lo, hi]))[0])
    lane = round(lat_range + VEHICLE_WIDTH_M, 2)
    crossing = round(max(along_range, MIN_CROSSING_WIDTH_M), 2)
    waits = []
    for e in events:
        _, py = e.frame.fmap.positions(e.ped.x, e.ped.y)
        still = (e.ped.speed < 0.2) & (py < 0)
        waits.extend(py[still].tolist())
    site = SiteGeometry(lane_width=lane, crossing_width=crossing,
                        kerb_near_y=-lane / 2, kerb_far_y=lane / 2)
    basis = {
        "vehicle_lateral_range_m": round(lat_range, 3),
        "crossing_along_range_m": round(along_range, 3),
        "ped_wait_y_median": round(float(np.median(waits)), 3) if waits else None,
        "site_centre_x": round(float(centre[0]), 3), "site_centre_y": round(float(centre[1]), 3),
        "road_direction_deg": round(math.degrees(math.atan2(mean_dir[1], mean_dir[0])), 2),
        "events": len(events), "vehicles_through_section": len(lat_list),
    }
    return SiteEstimate(site, basis)


def to_clips(events: Sequence[Event], site: SiteGeometry) -> list[Clip]:
    """Pipeline input: one clip per event, its frame fixed by the reader."""
    clips = []
    for e in events:
        extra = {"file": e.file, "event": e.event, "sampling_interval_s": round(e.dt_raw, 6),
                 "sampling_interval_estimate_s": round(e.dt_estimate, 6),
                 "path_deviation_m": round(e.frame.deviation_m, 3),
                 "path_heading_change_deg": round(e.frame.heading_change_deg, 2),
                 "path_extrapolated_m": round(e.frame.extrapolated_m, 3)}

        def frame_for(v: Track, p: Track, fmap: FrameMap = e.frame.fmap,
                      extra: dict[str, Any] = extra) -> tuple[FrameMap, SiteGeometry, dict]:
            return fmap, site, dict(extra)

        clips.append(Clip(e.clip, "cqut", DT, [e.ped], [e.veh], frame_for))
    return clips


class Loaded(NamedTuple):
    clips: list[Clip]
    report: ReadReport
    sites: dict[str, SiteEstimate]  # per file: one file is one recording site


def estimate_sites(events: Sequence[Event]) -> dict[str, SiteEstimate]:
    """One site per file (each upstream file is one recording, in its own ground
    frame); a file with too few events to estimate takes the pooled estimate."""
    by_file: dict[str, list[Event]] = {}
    for e in events:
        by_file.setdefault(e.file, []).append(e)
    pooled: SiteEstimate | None = None
    out = {}
    for name, evs in by_file.items():
        try:
            out[name] = estimate_site(evs)
        except ValueError:
            pooled = pooled or estimate_site(events)
            out[name] = SiteEstimate(pooled.site, {**pooled.basis, "pooled_over_files": True})
    return out


def load_clips(root: str | os.PathLike[str] | None = None,
               files: Sequence[Path] | None = None) -> Loaded:
    """Read, check, frame and resample every event; estimate each file's site."""
    events, rep = read_events(root, files)
    sites = estimate_sites(events)
    clips = [c for name, est in sites.items()
             for c in to_clips([e for e in events if e.file == name], est.site)]
    return Loaded(clips, rep, sites)


def extract(root: str | os.PathLike[str] | None = None, window_s: float = 6.0,
            files: Sequence[Path] | None = None, **kw: Any):  # type: ignore[no-untyped-def]
    """Reader + the project's pipeline (strict matching: events are one-to-one).
    Returns (ExtractionResult, Loaded); the reader's report and the site's basis go
    into the set's ``extra`` beside the pipeline's settings and stages."""
    from data.extract import extract_pairs

    loaded = load_clips(root, files)
    res = extract_pairs(loaded.clips, strict=True, window_s=window_s, source="cqut", **kw)
    res.set.extra["reader"] = loaded.report.to_dict()
    res.set.extra["site_basis"] = {name: est.basis for name, est in loaded.sites.items()}
    return res, loaded


DEFAULT_WINDOW_S = 4.0  # s: CQUT events are short (median ~6 s); 6 s keeps about a third


def main(root: str | None, window_s: float | None, out: str) -> int:
    """``python -m data.extract --source cqut``: read, extract, write, print the counts."""
    from data.canonical import write_set
    from data.extract import format_stages

    window_s = DEFAULT_WINDOW_S if window_s is None else window_s
    try:
        res, loaded = extract(root, window_s)
        write_set(res.set, out)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rep = loaded.report
    print(f"cqut reader ({', '.join(rep.files)}): {format_stages(rep.stages())}")
    if rep.superseded:
        print(f"  not read (a _v2 revision is present): {', '.join(rep.superseded)}")
    drops = ", ".join(f"{k} {v}" for k, v in rep.dropped.items() if v)
    print(f"  dropped: {drops or 'none'}; sampling intervals (s): {rep.intervals}")
    for name, est in loaded.sites.items():
        g, b = est.site, est.basis
        print(f"  site of {name}: lane width {g.lane_width} m (vehicle centres spread "
              f"{b['vehicle_lateral_range_m']} m + {VEHICLE_WIDTH_M} m), crossing width "
              f"{g.crossing_width} m (where pedestrians cross, 5-95 %), kerbs +-{g.lane_width / 2} m "
              f"(pedestrians wait at y = {b['ped_wait_y_median']} m)")
    print(f"cqut (strict, window {window_s} s): {format_stages(res.stages)}")
    print(f"wrote {len(res.set)} pairs to {out}")
    return 0
