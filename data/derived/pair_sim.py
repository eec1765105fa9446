"""The simulation a data set's pairs are replayed or imitated in: its site, its dt, its length.

Why in the data layer: behavioural cloning (training) and the rollout evaluator (fitting)
both simulate a data set's pairs, and must build the same ``SimConfig`` for them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from pedmujoco.sim.batch import SimConfig


def speed_belief_sds(data: Any) -> dict[str, Any]:
    """The initial belief's speed sds (m/s) from the data: the sd of every sample's speed of
    each agent over all pairs (paper: the initial speed sd comes from "the variability of speed
    observed in the data"). Without pairs, or for a column without variability, SimConfig's
    constant stays.

    Why pooled over samples: before the first look the observer knows only what speeds such
    agents have at this site, which is the spread of speeds the data holds."""
    pairs = getattr(data, "pairs", None)
    if not pairs:
        return {}
    out: dict[str, Any] = {}
    for name, col in (("ped_speed_belief_sd", "ped_speed"), ("veh_speed_belief_sd", "veh_speed")):
        v = np.concatenate([np.asarray(getattr(p, col), dtype=float) for p in pairs])
        v = v[np.isfinite(v)]
        if len(v) >= 2 and np.std(v) > 0:  # else (a constant column) SimConfig's constant stays
            out[name] = float(max(np.std(v, ddof=1), MIN_SPEED_BELIEF_SD))
    return out


MIN_SPEED_BELIEF_SD = 0.05  # m/s: a floor so a near-constant column keeps the Kalman prior regular


def sim_config_for(data: Any, dt: float, horizon_steps: int, base: SimConfig | None = None,
                   policy: Any = None) -> SimConfig:
    """The simulation of ``data``'s pairs: ``base``, else the simulation a trained ``policy``
    saved with its run (``policy.sim_config``: its rewards, bodies, noises, extent and
    initial belief, as in training), else ``SimConfig()``; at the data's site (``data.site``,
    if it has one) and ``dt`` (s), with ``max_time`` raised if needed so that
    ``horizon_steps`` steps fit, and the initial speed sds from the data's speed variability
    (:func:`speed_belief_sds`). A run's extent is kept even over a ``base``: its
    observations must be scaled as in training; so are its right of way (its rewards and its
    picture) and its ``context_k`` (its driver's observation width)."""
    run_cfg = getattr(policy, "sim_config", None)
    run_cfg = run_cfg if isinstance(run_cfg, SimConfig) else None
    cfg = base or run_cfg or SimConfig()
    if run_cfg is not None:
        cfg = dataclasses.replace(cfg, extent=run_cfg.extent, right_of_way=run_cfg.right_of_way,
                                  context_k=run_cfg.context_k)
    site = getattr(data, "site", None)
    if site is not None:
        cfg = dataclasses.replace(cfg, geometry=site)
    cfg = dataclasses.replace(cfg, **speed_belief_sds(data))
    cfg = dataclasses.replace(cfg, dt=dt)
    if cfg.max_steps < horizon_steps:
        cfg = dataclasses.replace(cfg, max_time=horizon_steps * dt)
    return cfg
