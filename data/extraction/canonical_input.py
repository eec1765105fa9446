"""A canonical set as the pipeline's input: each pair a clip in the crossing frame, and
the pairs re-extracted from it given back their identity.

Why its own module: re-windowing a converted data set (e.g. Leeds) with other thresholds
or re-extracting an extracted one (``python -m data.extract --source canonical``) runs
the same pipeline on pairs instead of a reader's clips; these two steps around it are
what makes that stable (the same ids, the input's provenance, a byte-identical CSV).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from data.canonical.load import InteractionSet, Pair, make_set
from data.extraction.pipeline import ExtractionResult
from data.extraction.tracks import IDENTITY, Clip, FrameMap, Track
from pedmujoco.world.geometry import SiteGeometry


def _context_tracks(p: Pair) -> list[Track]:
    """A pair's context tracks as the clip's other road users (crossing frame, its grid)."""
    if p.context is None:
        return []
    c = p.context
    return [Track(kind, tid, np.round(c.t[r] / p.dt).astype(int), c.x[r], c.y[r], c.speed[r],
                  c.heading[r]) for kind, tid, r in c.tracks()]


def clips_from_set(s: InteractionSet) -> list[Clip]:
    """Treat each canonical pair as a clip in the crossing frame, so the pipeline can
    re-window a converted data set (e.g. Leeds) with other thresholds. A pair's context
    tracks become the clip's other road users, so a re-windowed pair keeps its context."""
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

        clips.append(Clip(p.pair_id, p.source, p.dt, [ped], [veh], frame_for,
                          _context_tracks(p)))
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
