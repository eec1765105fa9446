"""Where training episodes start: embedded start states and the default site, or a data set's.

Why apart from the trainer: a new run and a resumed one must build the same simulation
and start-state sampler from the settings, and a resumed run must notice when its data
set changed (``data_info`` carries the sha256 of its CSV and of its meta.json).
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from data.canonical import load_set, meta_path
from data.kde import StartStateKDE
from pedmujoco.sim import SimConfig
from pedmujoco.start_states import EmbeddedStartSampler, StartSampler
from training.config import TrainConfig
from training.run_dir import RunError


@dataclass
class Site:
    sim_cfg: SimConfig
    sampler: StartSampler
    data_info: dict[str, Any] = field(default_factory=dict)


def training_site(cfg: TrainConfig) -> Site:
    """Embedded start states and default geometry, or a data set's KDE and its site."""
    if not cfg.data:
        sim_cfg = SimConfig()
        return Site(sim_cfg, EmbeddedStartSampler(sim_cfg.geometry))
    path = Path(cfg.data)
    if not path.is_file():
        raise RunError(f"--data {path}: no such file")
    try:
        s = load_set(path)
        kde = StartStateKDE.from_set(s)
    except ValueError as e:  # DataFormatError is a ValueError and names file/row/column
        raise RunError(f"--data {path}: not a valid canonical data set: {e}") from e
    sim_cfg = SimConfig(geometry=s.site)
    if abs(s.dt - sim_cfg.dt) > 1e-9:
        print(f"note: data set dt {s.dt} s differs from the control step {sim_cfg.dt} s; "
              "only its start states are used", file=sys.stderr)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    meta_digest = hashlib.sha256(meta_path(path).read_bytes()).hexdigest()  # the site lives there
    return Site(sim_cfg, kde, {"path": str(path.resolve()), "sha256": digest,
                               "meta_sha256": meta_digest, "source": s.source,
                               "pairs": len(s), "site": s.site.to_dict()})
