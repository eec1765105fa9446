"""The simulation a data set's pairs are replayed or imitated in: its site, its dt, its length.

Why in the data layer: behavioural cloning (training) and the rollout evaluator (fitting)
both simulate a data set's pairs, and must build the same ``SimConfig`` for them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pedmujoco.sim import SimConfig


def sim_config_for(data: Any, dt: float, horizon_steps: int, base: SimConfig | None = None,
                   policy: Any = None) -> SimConfig:
    """``base`` (default ``SimConfig()``) at the data's site (``data.site``, if it has one) and
    ``dt`` (s), with ``max_time`` raised if needed so that ``horizon_steps`` steps fit. A
    ``policy`` with a ``sim_config`` (a trained run) brings its scenario extent: its
    observations are scaled as in training."""
    cfg = base or SimConfig()
    run_cfg = getattr(policy, "sim_config", None)
    if isinstance(run_cfg, SimConfig):
        cfg = dataclasses.replace(cfg, extent=run_cfg.extent)
    site = getattr(data, "site", None)
    if site is not None:
        cfg = dataclasses.replace(cfg, geometry=site)
    cfg = dataclasses.replace(cfg, dt=dt)
    if cfg.max_steps < horizon_steps:
        cfg = dataclasses.replace(cfg, max_time=horizon_steps * dt)
    return cfg
