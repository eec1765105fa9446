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

This module is the pipeline (``read_events``, ``load_clips``, ``extract``) and the
command line (``main``); the steps live in ``data.readers.cqut_read`` (files, parsing, cell
checks), ``data.readers.cqut_sampling`` (sampling interval, position outliers, resampling)
and ``data.readers.cqut_frame`` (conflict point, crossing frame, site estimate). Their public
names are importable from here.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from data.canonical.load import MAX_SPEED, write_set
from data.extraction.pipeline import extract_pairs, format_stages
from data.extraction.tracks import Clip, FrameMap, Track
from data.readers.cqut_frame import (
    FIT_HALF_LENGTH_M,
    MAX_EXTRAPOLATION_M,
    MAX_HEADING_CHANGE_DEG,
    MIN_FIT_LENGTH_M,
    VEHICLE_WIDTH_M,
    Event,
    EventFrame,
    SiteEstimate,
    conflict_point,
    estimate_site,
    estimate_sites,
    event_frame,
)
from data.readers.cqut_read import (
    COLUMNS,
    DEFAULT_ROOT,
    ENV_VAR,
    FILE_GLOB,
    RawEvent,
    data_files,
    read_file,
    resolve_root,
    superseded_files,
)
from data.readers.cqut_sampling import (
    CANDIDATE_INTERVALS_S,
    DT,
    JUMP_FACTOR,
    JUMP_SLACK,
    MAX_RATIO_SPREAD,
    MIN_MOVING_STEPS,
    PED_MOVING_SPEED,
    SNAP_TOLERANCE,
    VEH_MOVING_SPEED,
    Interval,
    estimate_interval,
    find_jump,
    resample,
)
from pedmujoco.world.geometry import SiteGeometry

__all__ = [
    "COLUMNS", "DEFAULT_ROOT", "DEFAULT_WINDOW_S", "DROP_REASONS", "DT", "ENV_VAR", "FILE_GLOB",
    "Event", "EventFrame", "Interval", "Loaded", "RawEvent", "ReadReport", "SiteEstimate",
    "conflict_point", "data_files", "estimate_interval", "estimate_site", "estimate_sites",
    "event_frame", "extract", "find_jump", "load_clips", "main", "read_events", "read_file",
    "resample", "resolve_root", "superseded_files", "thresholds", "to_clips",
]

DROP_REASONS = (
    "bad_cell", "speed_above_60", "interval_unknown", "interval_ambiguous",
    "interval_inconsistent", "position_jump", "no_conflict", "short_path", "curved_path",
)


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
    loaded = load_clips(root, files)
    res = extract_pairs(loaded.clips, strict=True, window_s=window_s, source="cqut", **kw)
    res.set.extra["reader"] = loaded.report.to_dict()
    res.set.extra["site_basis"] = {name: est.basis for name, est in loaded.sites.items()}
    return res, loaded


DEFAULT_WINDOW_S = 4.0  # s: CQUT events are short (median ~6 s); 6 s keeps about a third


def main(root: str | None, window_s: float | None, out: str) -> int:
    """``python -m data.extract --source cqut``: read, extract, write, print the counts."""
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
