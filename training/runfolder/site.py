"""Where training episodes start: embedded start states and the default site, or a data set's.

Why apart from the trainer: a new run and a resumed one must build the same simulation
and start-state sampler from the settings, and a resumed run must notice when its data
set changed (``data_info`` carries the sha256 of its CSV and of its meta.json). The
scenario's extent is chosen here too (docs/environment.md "Scenario extent"): derived
from the data's start states unless ``--extent`` gives one, and data outside a given
extent are refused, never truncated silently.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from data.canonical.checks import read_text
from data.canonical.load import load_set, meta_path
from data.derived.kde import PhysicalBounds, StartStateKDE
from data.derived.pair_sim import speed_belief_sds
from data.derived.segment_context import NoContextError, require_context
from data.derived.start_extent import (
    SEGMENT_S,
    describe,
    extent_from_states,
    outside_extent,
    outside_physical,
    start_states,
)
from pedmujoco.sim.batch import SimConfig
from pedmujoco.sim.config import RIGHTS_OF_WAY
from pedmujoco.world.extent import EXTENT_PRESETS, ScenarioExtent
from pedmujoco.world.start_states import EmbeddedStartSampler, StartSampler
from training.runfolder.context_starts import ContextStarts
from training.runfolder.run_dir import RunError
from training.settings.config import TrainConfig


@dataclass
class Site:
    sim_cfg: SimConfig
    sampler: StartSampler
    data_info: dict[str, Any] = field(default_factory=dict)
    context: ContextStarts | None = None  # runs with context: the data segments episodes start from


def parse_extent(text: str) -> ScenarioExtent | None:
    """``--extent``: '' -> None (derive), a preset's name ('default', 'leeds':
    ``pedmujoco.world.extent.EXTENT_PRESETS``), a JSON object or a JSON file of fields."""
    text = text.strip()
    if not text:
        return None
    if text in EXTENT_PRESETS:
        return EXTENT_PRESETS[text]
    where = "--extent"
    if not text.startswith("{"):
        path = Path(text)
        if not path.is_file():
            raise RunError(f"--extent {text!r}: neither a preset ({', '.join(EXTENT_PRESETS)}), "
                           "a JSON object nor a file")
        where = f"--extent {path}"
        try:  # UTF-8 with or without a byte-order mark, as the data files (issue 30, item 20)
            text = read_text(path)
        except ValueError as e:  # DataFormatError: names the file, row and byte
            raise RunError(f"--extent {e}") from e
        except OSError as e:
            raise RunError(f"{where}: cannot read: {e.strerror or e}") from e
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise RunError(f"{where}: bad JSON at line {e.lineno}: {e.msg}") from e
    try:
        return ScenarioExtent.from_dict(d, where=where)
    except ValueError as e:
        raise RunError(str(e)) from e


def _sim_config(extent: ScenarioExtent, **kw: Any) -> SimConfig:
    """The simulation of a run in ``extent``: its time limit is the truncation."""
    return dataclasses.replace(SimConfig(**kw), extent=extent, max_time=extent.time_limit)


def training_site(cfg: TrainConfig, resumed: ScenarioExtent | None = None) -> Site:
    """Embedded start states and default geometry, or a data set's KDE and its site.
    ``resumed``: the extent a resumed run saved (runs from before extents: the default),
    used as it is; data outside it are warned about, not refused (the run is under way)."""
    given = resumed or parse_extent(cfg.extent)
    if cfg.right_of_way not in RIGHTS_OF_WAY:
        raise RunError(f"--right-of-way {cfg.right_of_way!r}: expected one of {', '.join(RIGHTS_OF_WAY)}")
    if not cfg.data:
        sim_cfg = _sim_config(given or ScenarioExtent(), initial_belief=cfg.initial_belief,
                              right_of_way=cfg.right_of_way)
        return Site(sim_cfg, EmbeddedStartSampler(sim_cfg.geometry, extent=sim_cfg.extent))
    path = Path(cfg.data)
    if not path.is_file():
        raise RunError(f"--data {path}: no such file")
    try:
        s = load_set(path)
    except ValueError as e:  # DataFormatError is a ValueError and names file/row/column
        raise RunError(f"--data {path}: not a valid canonical data set: {e}") from e
    if cfg.context_k:
        try:
            require_context(s, f"a run with --context-k {cfg.context_k}", f"--data {path}")
        except NoContextError as e:
            raise RunError(str(e)) from e
    # Every 2 s segment start (t = 0, 2 s, 4 s, ...), the states fitting starts rollouts from
    # (docs/environment.md "Start states"); the extent is derived from the same states, and
    # evaluation's warning counts them too (data.derived.start_extent.start_states).
    states = start_states(s)
    if not states:
        raise RunError(f"--data {path}: no pair is at least {SEGMENT_S} s long")
    if given is not None:
        outside = outside_extent(states, given)
        if outside and resumed is not None:
            print(f"warning: --data {path}: {describe(outside, len(states), given)} of the run's "
                  "saved extent; the KDE never samples them", file=sys.stderr)
        elif outside:
            raise RunError(f"--data {path}: {describe(outside, len(states), given)} of the --extent "
                           "given; widen --extent or leave it out to derive it from the data")
        extent = given
    else:
        try:
            extent = extent_from_states(states)
        except ValueError as e:  # a start state beyond the physical limits: no extent holds it
            raise RunError(f"--data {path}: {e}") from e
    physical = outside_physical(states, extent)
    if physical:
        print(f"note: --data {path}: {describe(physical, len(states), extent)}; the start-state "
              "KDE never samples such states", file=sys.stderr)
    try:
        kde = StartStateKDE(states, bounds=PhysicalBounds.from_extent(extent))
    except ValueError as e:
        raise RunError(f"--data {path}: no start-state KDE: {e}") from e
    if kde.fixed:
        fixed = ", ".join(f"{k} = {v:g}" for k, v in kde.fixed.items())
        print(f"note: --data {path}: constant in the data, held fixed (not in the KDE): {fixed}",
              file=sys.stderr)
    sim_cfg = _sim_config(extent, geometry=s.site, initial_belief=cfg.initial_belief,
                          right_of_way=cfg.right_of_way, context_k=cfg.context_k, **speed_belief_sds(s))
    if abs(s.dt - sim_cfg.dt) > 1e-9:
        print(f"note: data set dt {s.dt} s differs from the control step {sim_cfg.dt} s; "
              "only its start states are used", file=sys.stderr)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    meta_digest = hashlib.sha256(meta_path(path).read_bytes()).hexdigest()  # the site lives there
    info = {"path": str(path.resolve()), "sha256": digest, "meta_sha256": meta_digest,
            "source": s.source, "pairs": len(s), "site": s.site.to_dict(),
            "extent": "given" if given is not None else "derived", "fixed_features": kde.fixed}
    starts = None
    if cfg.context_k:  # the segments' contexts live in meta.json's hash too (its context record)
        try:  # from the segment starts the KDE could sample (not a pedestrian already across)
            starts = ContextStarts(s, cfg.context_share, sim_cfg.dt, sim_cfg.max_steps + 1,
                                   keep=PhysicalBounds.from_extent(extent).valid,
                                   obstacles=cfg.context_obstacles)
        except ValueError as e:
            raise RunError(f"--data {path}: no segment to start an episode with context from: {e}") from e
        info["context_segments"] = len(starts)
        info["context_segments_dropped"] = starts.dropped
    return Site(sim_cfg, kde, info, starts)
