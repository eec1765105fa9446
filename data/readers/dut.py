"""Reader for the public DUT crosswalk data (``../shared/data/dut``; see its README).

Why each step:
- the raw CSVs are validated cell by cell (file, row, column named) because a bad
  cell would otherwise end up as a silent outlier in fitting;
- tracks are resampled from 23.976 fps to the simulator's ``dt = 0.1 s`` on one
  clip-wide grid, so pedestrian and vehicle samples line up exactly;
- the drone frame moves by up to ~2 m between clips, so positions are shifted into
  the reference clip's frame with the offsets annotated in ``data/readers/dut_site.txt``
  (or estimated from the clip's background: ``data.readers.dut_offset``);
- each (vehicle, pedestrian) gets its own crossing frame: origin at the crossing
  point on the vehicle's lane centre, the vehicle approaching from +x, the
  pedestrian crossing towards +y (a reflection when needed), and its own site
  geometry (near/far kerb depend on the lane and on the walking direction).

This module is the reader's pipeline (``load_clips``: files -> tracks on the 0.1 s grid
-> crossers and others -> clips); the steps live in ``data.readers.dut_read`` (folder,
files, CSV checks), ``data.readers.dut_frame`` (the annotated site, each pair's crossing
frame) and ``data.readers.dut_offset`` (each clip's offset against the reference clip).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from data.extraction.tracks import Clip, Track
from data.readers.dut_frame import DutSite, load_site, make_frame_for
from data.readers.dut_offset import clip_offset
from data.readers.dut_read import available_clips, clip_files, read_raw, resolve_root

FPS = 23.976  # frames per second of the DUT videos
DT = 0.1  # s, resampled step
CROSSER_Y_MARGIN = 3.0  # m beyond the zebra along the road where a crossing still counts


def _resample(kind: str, tid: int, d: dict[str, np.ndarray], offset: tuple[float, float]) -> Track | None:
    """Linear interpolation of the frame-rate track onto t = k * DT (clip time)."""
    t = (d["frame"] - 1.0) / FPS
    k = np.arange(math.ceil(t[0] / DT - 1e-9), math.floor(t[-1] / DT + 1e-9) + 1)
    if len(k) < 2:
        return None
    tk = k * DT
    x = np.interp(tk, t, d["x_est"]) - offset[0]
    y = np.interp(tk, t, d["y_est"]) - offset[1]
    if kind == "ped":
        vx, vy = np.interp(tk, t, d["vx_est"]), np.interp(tk, t, d["vy_est"])
        speed, heading = np.hypot(vx, vy), np.arctan2(vy, vx)
    else:
        heading = np.interp(tk, t, np.unwrap(d["psi_est"]))
        speed = np.abs(np.interp(tk, t, d["vel_est"]))
    return Track(kind, tid, k.astype(int), x, y, speed, heading)


def _is_crosser(site: DutSite, tr: Track) -> bool:
    """The pedestrian crosses the carriageway's centre line on (or near) the zebra."""
    s = tr.x - site.centre_line_x
    idx = np.flatnonzero(np.sign(s[:-1]) != np.sign(s[1:]))
    lo, hi = site.zebra_y_min - CROSSER_Y_MARGIN, site.zebra_y_max + CROSSER_Y_MARGIN
    return bool(np.any((tr.y[idx] >= lo) & (tr.y[idx] <= hi)))


def load_clips(
    root: str | os.PathLike[str] | None = None,
    clips: Sequence[int] | None = None,
    site: DutSite | None = None,
) -> list[Clip]:
    """All (or the given) DUT clips as pipeline input, in reference-clip metres."""
    r = resolve_root(root)
    site = site or load_site()
    out = []
    for n in clips or available_clips(r):
        files = clip_files(r, n)
        off, clip_meta = clip_offset(r, n, site)
        tracks: dict[str, list[Track]] = {"ped": [], "veh": []}
        for kind in ("ped", "veh"):
            for tid, d in read_raw(files[kind], kind).items():
                tr = _resample(kind, tid, d, off)
                if tr is not None:
                    tracks[kind].append(tr)
        crossers = [p for p in tracks["ped"] if _is_crosser(site, p)]
        others = [p for p in tracks["ped"] if not _is_crosser(site, p)]
        out.append(
            Clip(f"dut{n:02d}", "dut", DT, crossers, tracks["veh"],
                 make_frame_for(site, clip_meta), others)
        )
    return out
