"""The four stages of the extraction pipeline and their thresholds (``data.extraction.pipeline``
chains them; its docstring gives each stage and the paper's numbers).

Why its own module: each stage is a filter of (vehicle, pedestrian) links with one rule
set by the fields of :class:`ExtractionSettings`, so a threshold and the stage that uses it
are read together here, apart from the counting and the canonical pairs the pipeline makes
of what survives.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from data.extraction.tracks import Clip, FrameMap, Track
from pedmujoco.world.geometry import SiteGeometry


@dataclass(frozen=True)
class ExtractionSettings:
    """The pipeline's thresholds; defaults are the paper's (``data.extraction.pipeline``'s docstring)."""

    strict: bool = True
    """The paper's one-to-one matching; False = relaxed crowd matching (DUT)."""
    veh_upstream: float = 25.0
    """m: the vehicle within this far upstream of the crossing (0 <= x <= this)."""
    ped_max_dx: float = 20.0
    """m: the pedestrian's |x| from the crossing point."""
    ped_max_behind_kerb: float = 5.0
    """m: the pedestrian at most this far behind the near kerb."""
    truncate_dx: float = 10.0
    """m: the pedestrian zone |x| <= this."""
    veh_zone_half_length: float = 25.0
    """m: the vehicle zone |x| <= this."""
    window_s: float = 6.0
    """s: the synchronised window kept; shorter overlaps are dropped."""
    parked_speed: float = 0.5
    """m/s: a vehicle never faster than this is parked."""
    veh_upstream_at_start: bool = True
    """The vehicle is upstream (x > 0) at the window start."""
    ped_near_side_at_start: bool = True
    """The pedestrian is on the near side (y < 0) at the window start."""
    veh_lane_margin: float | None = 1.0
    """m beyond the lane edge the vehicle may drift; None = off."""
    veh_max_heading_dev: float | None = None
    """rad from pi over the window; None = off."""
    per_vehicle: int | None = 1
    """Relaxed only: pedestrians kept per vehicle; None keeps every crossing pedestrian."""
    source: str | None = None
    """Source name of the set; None = the first clip's."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class Link:
    """A (vehicle, pedestrian) candidate of one clip: both on their common time steps, in the
    pair's crossing frame."""

    clip: Clip
    veh: Track
    ped: Track
    fmap: FrameMap
    site: SiteGeometry
    extra: dict[str, Any]
    k: np.ndarray  # common time indices
    vx: np.ndarray
    vy: np.ndarray
    px: np.ndarray
    py: np.ndarray
    iv: np.ndarray  # indices into veh arrays
    ip: np.ndarray  # indices into ped arrays
    crowd_size: int = 0
    pet: float = np.inf


def _common(a: Track, b: Track) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.intersect1d(a.k, b.k)
    return k, np.searchsorted(a.k, k), np.searchsorted(b.k, k)


def _crossing_time(k: np.ndarray, v: np.ndarray, dt: float) -> float:
    """First time (s) ``v`` changes sign from negative to non-negative, interpolated."""
    idx = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
    if len(idx) == 0:
        return np.nan
    i = idx[0]
    f = -v[i] / (v[i + 1] - v[i])
    return float((k[i] + f * (k[i + 1] - k[i])) * dt)


def _link(clip: Clip, veh: Track, ped: Track) -> Link | None:
    got = clip.frame_for(veh, ped)
    if got is None:
        return None
    fmap, site, extra = got
    k, iv, ip = _common(veh, ped)
    if len(k) == 0:
        return None
    vx, vy = fmap.positions(veh.x[iv], veh.y[iv])
    px, py = fmap.positions(ped.x[ip], ped.y[ip])
    return Link(clip, veh, ped, fmap, site, extra, k, vx, vy, px, py, iv, ip)


def find_links(clip: Clip, cfg: ExtractionSettings, stages: dict[str, int]) -> list[Link]:
    """Stage 1: (moving vehicle, pedestrian) pairs that are near the crossing at a common time."""
    vehs = [v for v in clip.vehs if v.speed.max(initial=0.0) >= cfg.parked_speed]
    stages["pedestrians"] += len(clip.peds)
    stages["vehicles_moving"] += len(vehs)
    links: list[Link] = []
    for veh in vehs:
        for ped in clip.peds:
            ln = _link(clip, veh, ped)
            if ln is None:
                continue
            s = ln.site
            ok = (
                (ln.vx >= 0)
                & (ln.vx <= cfg.veh_upstream)
                & (np.abs(ln.px) <= cfg.ped_max_dx)
                & (ln.py >= s.kerb_near_y - cfg.ped_max_behind_kerb)
                & (ln.py <= s.kerb_far_y)
            )
            if ok.any():
                links.append(ln)
    per_veh: dict[int, int] = {}
    for ln in links:
        per_veh[id(ln.veh)] = per_veh.get(id(ln.veh), 0) + 1
    for ln in links:
        ln.crowd_size = per_veh[id(ln.veh)]
    return links


def match_links(clip: Clip, links: list[Link], cfg: ExtractionSettings) -> list[Link]:
    """Stage 2: strict one-to-one matching, or the relaxed 'crosses the vehicle's path' rule."""
    if cfg.strict:
        per_ped: dict[int, list[Link]] = {}
        for ln in links:
            per_ped.setdefault(id(ln.ped), []).append(ln)
        one_veh = [lns[0] for lns in per_ped.values() if len(lns) == 1]
        cnt: dict[int, int] = {}
        for ln in one_veh:
            cnt[id(ln.veh)] = cnt.get(id(ln.veh), 0) + 1
        return [ln for ln in one_veh if cnt[id(ln.veh)] == 1]
    out = []
    for ln in links:
        tp = _crossing_time(ln.k, ln.py, clip.dt)
        if np.isnan(tp):
            continue
        i = int(np.clip(np.searchsorted(ln.k * clip.dt, tp), 0, len(ln.k) - 1))
        if abs(ln.px[i]) > cfg.truncate_dx or not (0.0 <= ln.vx[i] <= cfg.veh_upstream):
            continue
        tv = _crossing_time(ln.k, -ln.vx, clip.dt)
        ln.pet = abs(tp - tv) if not np.isnan(tv) else 1e6 + tp
        out.append(ln)
    return out


def window_links(matched: list[Link], n_win: int, cfg: ExtractionSettings) -> list[tuple[Link, slice]]:
    """Stage 3: truncation to the zones and the synchronised window of ``n_win`` steps."""
    windowed: list[tuple[Link, slice]] = []
    for ln in matched:
        ped_in = np.flatnonzero(np.abs(ln.px) <= cfg.truncate_dx)
        veh_in = np.flatnonzero(np.abs(ln.vx) <= cfg.veh_zone_half_length)
        if len(ped_in) == 0 or len(veh_in) == 0:
            continue
        start, stop = max(ped_in[0], veh_in[0]), min(ped_in[-1], veh_in[-1])
        if (ln.k[stop] - ln.k[start]) < n_win or stop - start < n_win:
            continue
        if cfg.veh_upstream_at_start and not ln.vx[start] > 0:
            continue
        if cfg.ped_near_side_at_start and not ln.py[start] < 0:
            continue
        sl = slice(start, start + n_win + 1)
        if cfg.veh_lane_margin is not None and np.any(
            np.abs(ln.vy[sl]) > ln.site.lane_width / 2 + cfg.veh_lane_margin
        ):
            continue  # not driving in its lane (e.g. still turning in from a side road)
        h = ln.fmap.headings(ln.veh.heading[ln.iv[sl]])
        if cfg.veh_max_heading_dev is not None and np.any(
            np.cos(h - np.pi) < np.cos(cfg.veh_max_heading_dev)
        ):
            continue  # turning into or out of the road: not an approach along the lane
        windowed.append((ln, sl))
    return windowed


def closest_per_vehicle(windowed: list[tuple[Link, slice]], per_vehicle: int) -> list[tuple[Link, slice]]:
    """Stage 4 (relaxed): per vehicle, the pedestrians with the smallest |PET|."""
    groups: dict[int, list[tuple[Link, slice]]] = {}
    for item in windowed:
        groups.setdefault(id(item[0].veh), []).append(item)
    return [it for g in groups.values() for it in sorted(g, key=lambda it: it[0].pet)[:per_vehicle]]
