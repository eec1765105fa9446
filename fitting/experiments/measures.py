"""What the crossing experiments measure per episode, and the table rows per cell.

Why apart from the runner: each measure is a pure function of the trajectories with a
stated definition (docs/environment.md "Crossing experiments"), testable on hand-made
arrays, and the same for every policy:

- who is first: the pedestrian passes the vehicle's path (y = 0) and the vehicle's centre
  the crossing point (x = 0), times interpolated between steps, as
  ``fitting.measures.outcomes.classify_outcomes``; an episode with a collision is not "pedestrian first";
- crossing onset: the time the pedestrian steps onto the road (passes the near kerb);
- yield: the vehicle's speed fell to <= ``YIELD_FRACTION`` of its start speed before the
  first of the two passings (a driver who passes first has not yielded);
- minimum time to collision: while the pedestrian's body overlaps the vehicle's lane band
  and is ahead of its front, (gap front-to-body) / vehicle speed; NaN if never;
- PET: the vehicle's passing time minus the pedestrian's (s; > 0 pedestrian first).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fitting.experiments.grid import MPH, Cell, Trajectories
from pedmujoco.world.geometry import AgentDims, SiteGeometry

YIELD_FRACTION = 0.5  # issue 28: the driver yields when its speed falls below half its start speed
Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def first_time(a: np.ndarray, dt: float) -> np.ndarray:
    """(N,) s: when each row of ``a`` (N, T) first becomes <= 0, linearly interpolated
    between steps; 0 if it starts there, NaN if never."""
    hit = a <= 0
    ever = hit.any(axis=1)
    k = np.argmax(hit, axis=1)
    rows = np.arange(len(a))
    prev, cur = a[rows, np.maximum(k - 1, 0)], a[rows, k]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(k > 0, prev / (prev - cur), 0.0)
    t = np.where(k > 0, (k - 1 + frac) * dt, 0.0)
    return np.where(ever, t, np.nan)


def per_episode(tr: Trajectories, geometry: SiteGeometry, dims: AgentDims) -> dict[str, np.ndarray]:
    """The measures of the module doc, (N,) each."""
    dt = tr.dt
    t_ped = first_time(-tr.ped_y, dt)
    t_veh = first_time(tr.veh_x, dt)
    ped_first = ~tr.collided & np.isfinite(t_ped) & ~(t_veh <= t_ped)
    onset = first_time(geometry.kerb_near_y - tr.ped_y, dt)
    # yield: the speed's minimum from the start up to the first passing (the whole episode if none)
    first = np.fmin(t_ped, t_veh)
    steps = tr.veh_speed.shape[1]
    k_end = np.where(np.isfinite(first), np.ceil(np.nan_to_num(first) / dt), steps - 1)
    window = np.arange(steps)[None, :] <= k_end[:, None]
    v_min = np.where(window, tr.veh_speed, np.inf).min(axis=1)
    yielded = v_min <= YIELD_FRACTION * tr.veh_speed[:, 0]
    # time to collision while the pedestrian is in the vehicle's path ahead of its front
    in_band = np.abs(tr.ped_y) <= dims.veh_width / 2 + dims.ped_radius
    gap = (tr.veh_x - dims.veh_length / 2) - (tr.ped_x + dims.ped_radius)  # m, front to body
    ok = in_band & (gap > 0) & (tr.veh_speed > 1e-3)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(ok, gap / np.where(ok, tr.veh_speed, 1.0), np.inf).min(axis=1)
    return {"t_ped": t_ped, "t_veh": t_veh, "ped_first": ped_first, "onset": onset,
            "yielded": yielded, "min_ttc": np.where(np.isfinite(ttc), ttc, np.nan),
            "pet": t_veh - t_ped, "collided": tr.collided}


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a share k/n (NaNs for n = 0): unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _num(x: float) -> float | None:
    """JSON-ready: NaN -> null."""
    return None if not math.isfinite(x) else float(x)


def share(flags: np.ndarray) -> dict[str, Any]:
    """A share with its 95 % Wilson interval and counts."""
    k, n = int(np.sum(flags)), int(len(flags))
    lo, hi = wilson(k, n)
    return {"p": _num(k / n) if n else None, "ci95": [_num(lo), _num(hi)], "k": k, "n": n}


def quartiles(x: np.ndarray) -> dict[str, Any]:
    """Median and quartiles of the finite values, and how many there were."""
    ok = x[np.isfinite(x)]
    if not len(ok):
        return {"median": None, "q25": None, "q75": None, "n": 0}
    q25, med, q75 = np.percentile(ok, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "n": int(len(ok))}


def _cell_head(c: Cell, gap_name: str) -> dict[str, Any]:
    return {"speed_mps": c.speed, "speed_mph": c.speed / MPH, "speed_kmh": c.speed * 3.6,
            gap_name: c.gap, "veh_x_m": c.veh_x}


def gap_acceptance_rows(cells: list[Cell], m: dict[str, np.ndarray], cell_idx: np.ndarray
                        ) -> list[dict[str, Any]]:
    """One row per cell: P(pedestrian first), crossing onset among those, collisions."""
    out = []
    for j, c in enumerate(cells):
        r = cell_idx == j
        out.append({**_cell_head(c, "gap_s"), "ped_first": share(m["ped_first"][r]),
                    "onset_s": quartiles(m["onset"][r][m["ped_first"][r]]),
                    "collision": share(m["collided"][r])})
    return out


def encounter_rows(cells: list[Cell], m: dict[str, np.ndarray], cell_idx: np.ndarray
                   ) -> list[dict[str, Any]]:
    """One row per cell: P(pedestrian first), yield rate, minimum TTC, PET, collisions."""
    out = []
    for j, c in enumerate(cells):
        r = cell_idx == j
        out.append({**_cell_head(c, "tta_s"), "ped_first": share(m["ped_first"][r]),
                    "yield": share(m["yielded"][r]), "min_ttc_s": quartiles(m["min_ttc"][r]),
                    "pet_s": quartiles(m["pet"][r]), "collision": share(m["collided"][r])})
    return out
