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
:mod:`data.readers.cqut`) feed it clips. The stages and their thresholds are
:mod:`data.extraction.stages`; a canonical set as input is :mod:`data.extraction.canonical_input`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from data.canonical.load import InteractionSet, Pair, make_set
from data.extraction.context import context_of
from data.extraction.stages import (
    ExtractionSettings,
    Link,
    closest_per_vehicle,
    find_links,
    match_links,
    window_links,
)
from data.extraction.tracks import Clip


class ExtractionResult(NamedTuple):
    set: InteractionSet
    stages: dict[str, int]
    settings: dict[str, Any]


def _pair_from_window(ln: Link, sl: slice, pair_id: str, context: bool) -> Pair:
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
        context=context_of(others, kk, dt, ln.fmap) if context else None,
    )


def extract_pairs(clips: Sequence[Clip], settings: ExtractionSettings | None = None, *,
                  context: bool = False, **overrides: Any) -> ExtractionResult:
    """Run the paper's pipeline over ``clips``; see the module docstring for the stages.

    ``context``: each pair also carries its context tracks, the clip's other road users
    over its window (``data.extraction.context``); the set is then written as format v2.
    It selects nothing, so the pairs are the same with and without it; it is not a field of
    the settings, so that a set without context records the same settings as before.
    ``overrides`` are fields of :class:`ExtractionSettings` (``strict=False``, ...)."""
    try:
        cfg = dataclasses.replace(settings or ExtractionSettings(), **overrides)
    except TypeError as e:
        raise TypeError(f"extract_pairs: {e}; settings are the fields of ExtractionSettings") from e
    stages = {"pedestrians": 0, "vehicles_moving": 0, "links": 0, "matched": 0, "windowed": 0}
    matched: list[Link] = []
    for clip in clips:
        links = find_links(clip, cfg, stages)
        stages["links"] += len(links)
        matched += match_links(clip, links, cfg)
    stages["matched"] = len(matched)
    windowed = window_links(matched, int(round(cfg.window_s / clips[0].dt)) if clips else 0, cfg)
    stages["windowed"] = len(windowed)
    if not cfg.strict and cfg.per_vehicle is not None:
        windowed = closest_per_vehicle(windowed, cfg.per_vehicle)
    stages["pairs"] = len(windowed)
    pairs = [
        _pair_from_window(ln, sl, f"{ln.clip.clip}_v{ln.veh.track_id}_p{ln.ped.track_id}",
                          context)
        for ln, sl in windowed
    ]
    pairs.sort(key=lambda p: p.pair_id)
    src = cfg.source or (clips[0].source if clips else "unknown")
    dt = clips[0].dt if clips else 0.1
    settings_d = cfg.to_dict()
    extra = {"extraction": {"settings": settings_d, "stages": stages}}
    return ExtractionResult(make_set(pairs, src, dt, extra=extra), stages, settings_d)


# --------------------------------------------------------------------------- CLI


def format_stages(stages: dict[str, int]) -> str:
    return " -> ".join(f"{k} {v}" for k, v in stages.items())
