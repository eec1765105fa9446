"""Geometry of CQUT-PVI events: the conflict point and crossing frame of each event,
and the site geometry estimated from the framed events of one recording.

The crossing frame is built from the vehicle's path near the conflict point (where
the pedestrian's path meets the vehicle's): a straight line fitted to the vehicle's
path within ``FIT_HALF_LENGTH_M`` of arc length of that point is the lane centre;
a path turning by more than ``MAX_HEADING_CHANGE_DEG`` over that stretch is too
curved for a straight approach. A vehicle track that ends before the pedestrian's
path is continued straight for at most ``MAX_EXTRAPOLATION_M`` to find the conflict
point. ``Event`` is one framed, resampled event, the record the site estimate and
the pipeline share; the site geometry is estimated from all kept events
(``estimate_site``, ``estimate_sites``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from data.extraction.tracks import FrameMap, Track
from pedmujoco.world.geometry import SiteGeometry

FIT_HALF_LENGTH_M = 8.0  # m of vehicle path either side of the conflict point for the line fit
MIN_FIT_LENGTH_M = 4.0  # m of path needed in that stretch
MAX_HEADING_CHANGE_DEG = 20.0  # deg over that stretch (16 m: a turn radius above ~46 m)
MAX_EXTRAPOLATION_M = 10.0  # m the vehicle's path may be continued straight to meet the ped's
VEHICLE_WIDTH_M = 1.8  # m, docs/design.md "Frame", added to the spread of vehicle centres
MIN_CROSSING_WIDTH_M = 2.0  # m, floor for the estimated crossing extent
SECTION_HALF_LENGTH_M = 10.0  # m either side of the site centre, across the road
SPREAD_PERCENTILES = (5.0, 95.0)  # robust extent of a spread of positions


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
