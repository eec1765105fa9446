"""The paper's extraction pipeline (Methods, "Dataset"), as one parameterised function.

Input: clips of resampled tracks in a site frame, and for each (vehicle, pedestrian)
a map into the crossing frame (docs/design.md "Frame"). Output: canonical pairs and the
number of candidates surviving each stage (the paper reports 311 -> 77 -> 34).

Stages, with the paper's thresholds as defaults (the fields of :class:`ExtractionSettings`,
also accepted as keyword arguments of :func:`extract_pairs`):

1. links: a vehicle within ``veh_upstream`` m upstream (0 <= x <= 25) while the
   pedestrian is within ``ped_max_dx`` m of the crossing along x (|x| <= 20) and at
   most ``ped_max_behind_kerb`` m behind the near kerb (or on the road), at a common time;
2. matching: strict (the paper) keeps a pedestrian with exactly one linked vehicle,
   then a vehicle with exactly one such pedestrian. Relaxed (for crowds, e.g. DUT)
   keeps a link when the pedestrian crosses the vehicle's path (its lane centre,
   near the crossing) while the vehicle is still upstream, whoever else is around,
   and records the crowd size;
3. truncation to |ped x| <= ``truncate_dx`` (10 m) and the vehicle's zone
   |veh x| <= ``veh_zone_half_length``; the synchronised window runs from the later
   entry to the earlier exit; pairs shorter than ``window_s`` (6 s) are dropped, the
   first 6 s are kept. Added here (named, on by default): at the window start the
   vehicle is upstream (x > 0) and the pedestrian on the near side (y < 0), so every
   pair starts as an approach. ``veh_max_heading_dev`` (off by default) can also drop
   vehicles turning into the road (DUT clip 10 has one; its heading starts ~85 deg
   off the road axis);
4. relaxed only: per vehicle the ``per_vehicle`` pedestrians whose lane crossing is
   closest in time to the vehicle's (smallest |PET|) are kept, so that a crowd does not
   multiply one vehicle trajectory.

The command line over it is :mod:`data.extract`; the readers (:mod:`data.readers.dut`,
:mod:`data.readers.cqut`) feed it clips.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from data.canonical.load import InteractionSet, Pair, make_set
from data.extraction.tracks import IDENTITY, Clip, FrameMap, Track
from pedmujoco.world.geometry import SiteGeometry


class ExtractionResult(NamedTuple):
    set: InteractionSet
    stages: dict[str, int]
    settings: dict[str, Any]


@dataclass
class _Link:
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


def _link(clip: Clip, veh: Track, ped: Track) -> _Link | None:
    got = clip.frame_for(veh, ped)
    if got is None:
        return None
    fmap, site, extra = got
    k, iv, ip = _common(veh, ped)
    if len(k) == 0:
        return None
    vx, vy = fmap.positions(veh.x[iv], veh.y[iv])
    px, py = fmap.positions(ped.x[ip], ped.y[ip])
    return _Link(clip, veh, ped, fmap, site, extra, k, vx, vy, px, py, iv, ip)


def _pair_from_window(ln: _Link, sl: slice, pair_id: str) -> Pair:
    dt = ln.clip.dt
    iv, ip = ln.iv[sl], ln.ip[sl]
    veh_h = np.mod(ln.fmap.headings(ln.veh.heading[iv]), 2 * np.pi)
    ped_hm = ln.fmap.headings(ln.ped.heading[ip])
    ped_h = np.arctan2(np.cos(ped_hm), np.sin(ped_hm))  # from +y, positive towards +x
    n = len(iv)
    others = [tr for tr in (*ln.clip.peds, *ln.clip.vehs, *ln.clip.others)
              if tr is not ln.ped and tr is not ln.veh]
    counts = np.zeros(n, dtype=int)
    kk = ln.k[sl]
    for tr in others:
        _, a, b = np.intersect1d(kk, tr.k, return_indices=True)
        if len(a):
            d = np.hypot(ln.ped.x[ip][a] - tr.x[b], ln.ped.y[ip][a] - tr.y[b])
            counts[a] += d <= 10.0
    meta = {
        "clip": ln.clip.clip,
        "ped_track_id": ln.ped.track_id,
        "veh_track_id": ln.veh.track_id,
        "time_offset_s": round(float(kk[0] * dt), 6),
        "n_others_within_10m": int(counts.max()) if n else 0,
        "crowd_size": int(ln.crowd_size),
        "reflected": bool(ln.fmap.reflected),
        **ln.extra,
    }
    return Pair(
        pair_id=pair_id,
        source=ln.clip.source,
        dt=dt,
        site=ln.site,
        t=np.round(np.arange(n) * dt, 9),
        ped_x=ln.px[sl],
        ped_y=ln.py[sl],
        ped_speed=ln.ped.speed[ip],
        ped_heading=ped_h,
        veh_x=ln.vx[sl],
        veh_y=ln.vy[sl],
        veh_speed=ln.veh.speed[iv],
        veh_heading=veh_h,
        meta=meta,
    )


@dataclass(frozen=True)
class ExtractionSettings:
    """The pipeline's thresholds; defaults are the paper's (see the module docstring)."""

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


def extract_pairs(clips: Sequence[Clip], settings: ExtractionSettings | None = None,
                  **overrides: Any) -> ExtractionResult:
    """Run the paper's pipeline over ``clips``; see the module docstring for the stages.

    ``overrides`` are fields of :class:`ExtractionSettings` (``strict=False``, ...)."""
    try:
        cfg = dataclasses.replace(settings or ExtractionSettings(), **overrides)
    except TypeError as e:
        raise TypeError(f"extract_pairs: {e}; settings are the fields of ExtractionSettings") from e
    stages = {"pedestrians": 0, "vehicles_moving": 0, "links": 0, "matched": 0, "windowed": 0}
    matched: list[_Link] = []
    for clip in clips:
        links = _links(clip, cfg, stages)
        stages["links"] += len(links)
        matched += _match(clip, links, cfg)
    stages["matched"] = len(matched)
    windowed = _windows(matched, int(round(cfg.window_s / clips[0].dt)) if clips else 0, cfg)
    stages["windowed"] = len(windowed)
    if not cfg.strict and cfg.per_vehicle is not None:
        windowed = _closest_per_vehicle(windowed, cfg.per_vehicle)
    stages["pairs"] = len(windowed)
    pairs = [
        _pair_from_window(ln, sl, f"{ln.clip.clip}_v{ln.veh.track_id}_p{ln.ped.track_id}")
        for ln, sl in windowed
    ]
    pairs.sort(key=lambda p: p.pair_id)
    src = cfg.source or (clips[0].source if clips else "unknown")
    dt = clips[0].dt if clips else 0.1
    settings_d = cfg.to_dict()
    extra = {"extraction": {"settings": settings_d, "stages": stages}}
    return ExtractionResult(make_set(pairs, src, dt, extra=extra), stages, settings_d)


def _links(clip: Clip, cfg: ExtractionSettings, stages: dict[str, int]) -> list[_Link]:
    """Stage 1: (moving vehicle, pedestrian) pairs that are near the crossing at a common time."""
    vehs = [v for v in clip.vehs if v.speed.max(initial=0.0) >= cfg.parked_speed]
    stages["pedestrians"] += len(clip.peds)
    stages["vehicles_moving"] += len(vehs)
    links: list[_Link] = []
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


def _match(clip: Clip, links: list[_Link], cfg: ExtractionSettings) -> list[_Link]:
    """Stage 2: strict one-to-one matching, or the relaxed 'crosses the vehicle's path' rule."""
    if cfg.strict:
        per_ped: dict[int, list[_Link]] = {}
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


def _windows(matched: list[_Link], n_win: int, cfg: ExtractionSettings) -> list[tuple[_Link, slice]]:
    """Stage 3: truncation to the zones and the synchronised window of ``n_win`` steps."""
    windowed: list[tuple[_Link, slice]] = []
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


def _closest_per_vehicle(windowed: list[tuple[_Link, slice]], per_vehicle: int) -> list[tuple[_Link, slice]]:
    """Stage 4 (relaxed): per vehicle, the pedestrians with the smallest |PET|."""
    groups: dict[int, list[tuple[_Link, slice]]] = {}
    for item in windowed:
        groups.setdefault(id(item[0].veh), []).append(item)
    return [it for g in groups.values() for it in sorted(g, key=lambda it: it[0].pet)[:per_vehicle]]


# --------------------------------------------------------------------------- canonical input


def clips_from_set(s: InteractionSet) -> list[Clip]:
    """Treat each canonical pair as a clip in the crossing frame, so the pipeline can
    re-window a converted data set (e.g. Leeds) with other thresholds."""
    clips = []
    for p in s.pairs:
        k = np.round(p.t / p.dt).astype(int)
        ped = Track("ped", p.meta.get("ped_track_id", 0), k, p.ped_x, p.ped_y, p.ped_speed,
                    np.pi / 2 - p.ped_heading)
        veh = Track("veh", p.meta.get("veh_track_id", 0), k, p.veh_x, p.veh_y, p.veh_speed,
                    p.veh_heading)
        site = p.site
        extra = {k2: v for k2, v in p.meta.items()
                 if k2 not in ("clip", "ped_track_id", "veh_track_id", "time_offset_s",
                               "n_others_within_10m", "crowd_size", "reflected")}

        def frame_for(v: Track, q: Track, site: SiteGeometry = site,
                      extra: dict[str, Any] = extra) -> tuple[FrameMap, SiteGeometry, dict]:
            return IDENTITY, site, dict(extra)

        clips.append(Clip(p.pair_id, p.source, p.dt, [ped], [veh], frame_for))
    return clips


def restore_canonical_identity(res: ExtractionResult, source: InteractionSet) -> ExtractionResult:
    """Give each pair re-extracted from a canonical set (``clips_from_set``) back the
    identity of the pair it came from, so that re-extracting is stable.

    The pipeline names a pair ``<clip>_v<veh>_p<ped>`` and treats each input pair as
    a clip, so without this the ids grow on every pass (``dut04_v2_p89_v2_p89``) and
    the provenance the input pair carried (its clip, its place in the clip, its crowd
    size, the number of others near it) is replaced by what the single-pair clip shows.
    Here the input pair's metadata is kept and ``time_offset_s`` moves by the new
    window's start. The input's extraction record is kept as ``input_extraction``.
    """
    pairs = []
    for p in res.set.pairs:
        src = source.by_id(p.meta["clip"])  # clips_from_set names each clip by its pair id
        meta = dict(src.meta)
        meta["time_offset_s"] = round(float(src.meta.get("time_offset_s", 0.0))
                                      + float(p.meta["time_offset_s"]), 6)
        pairs.append(dataclasses.replace(p, pair_id=src.pair_id, meta=meta))
    pairs.sort(key=lambda p: p.pair_id)
    extra = dict(source.extra)
    previous = extra.pop("input_extraction", extra.get("extraction"))
    extra["extraction"] = res.set.extra["extraction"]
    if previous is not None:
        extra["input_extraction"] = previous
    out = make_set(pairs, res.set.source, res.set.dt, site=source.site, extra=extra)
    return ExtractionResult(out, res.stages, res.settings)


# --------------------------------------------------------------------------- CLI


def format_stages(stages: dict[str, int]) -> str:
    return " -> ".join(f"{k} {v}" for k, v in stages.items())
