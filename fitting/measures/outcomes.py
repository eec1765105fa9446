"""Who crossed first and whether the vehicle yielded: each trajectory's outcome and the
outcome shares of a model (paper, Results).

Why its own module: the outcome is a rule on a whole trajectory (crossing times, the
vehicle's speed before the pedestrian's crossing), not a distribution score; the
evaluation's table, the study's figures and the crossing experiments' wording all
follow this one rule.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fitting.measures.features import States, projected_pet

# Outcome classification (see classify_outcomes)
YIELD_SPEED_FRACTION = 0.75  # vehicle yields if its speed fell to <= this x its start speed ...
YIELD_SPEED_MIN = 0.5  # m/s ... or to <= this, before the pedestrian crossed
OUTCOMES = ("vehicle_first", "ped_first_yield", "ped_first_no_yield", "undecided")


def _first_crossing_time(a: np.ndarray, length: int, dt: float) -> float:
    """Time (s, interpolated) at which ``a`` first becomes <= 0, NaN if never; 0 if at start."""
    a = a[:length]
    idx = np.nonzero(a <= 0)[0]
    if not len(idx):
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return 0.0
    frac = a[k - 1] / (a[k - 1] - a[k])
    return (k - 1 + frac) * dt


def classify_outcomes(s: States) -> list[str]:
    """One of :data:`OUTCOMES` per trajectory. The rule:

    1. Who crosses first: the pedestrian passes the crossing point's y (y = 0, the
       vehicle's path) and the vehicle its x (x = 0, its centre); the earlier of the
       two interpolated times wins. If only one happens within the trajectory, that
       agent is first; if neither, the sign of the projected PET at the last sample
       decides (> 0 pedestrian first); if that is undefined: "undecided".
    2. Yielding (pedestrian first only): between the start and the pedestrian's
       crossing (the whole trajectory if it did not cross), the vehicle's speed fell to
       ``<= max(YIELD_SPEED_FRACTION * start speed, YIELD_SPEED_MIN)``.
    """
    out = []
    for r in range(s.shape[0]):
        n = int(s.length[r])
        t_ped = _first_crossing_time(-s.ped_y[r], n, s.dt)
        t_veh = _first_crossing_time(s.veh_x[r], n, s.dt)
        if np.isfinite(t_ped) and np.isfinite(t_veh):
            ped_first: bool | None = t_ped < t_veh
        elif np.isfinite(t_ped):
            ped_first = True
        elif np.isfinite(t_veh):
            ped_first = False
        else:
            k = n - 1
            pet = projected_pet(s.ped_y[r, k], s.ped_speed[r, k], s.ped_heading[r, k],
                                s.veh_x[r, k], s.veh_speed[r, k])
            ped_first = None if not np.isfinite(pet) else bool(pet > 0)
        if ped_first is None:
            out.append("undecided")
        elif not ped_first:
            out.append("vehicle_first")
        else:
            k_end = n if not np.isfinite(t_ped) else int(np.ceil(t_ped / s.dt)) + 1
            v = s.veh_speed[r, : max(k_end, 1)]
            threshold = max(YIELD_SPEED_FRACTION * s.veh_speed[r, 0], YIELD_SPEED_MIN)
            out.append("ped_first_yield" if np.nanmin(v) <= threshold else "ped_first_no_yield")
    return out


def outcome_shares(model_classes: Sequence[str], real_classes: Sequence[str] | None = None,
                   segment: np.ndarray | None = None) -> dict[str, float]:
    """Share of each outcome among the trajectories; with the real classes and each
    row's segment, also ``agreement``: the share of rollouts whose outcome is the real one."""
    n = max(len(model_classes), 1)
    out = {o: sum(c == o for c in model_classes) / n for o in OUTCOMES}
    if real_classes is not None and segment is not None:
        out["agreement"] = float(np.mean([c == real_classes[g] for c, g in zip(model_classes, segment,
                                                                                strict=True)]))
    return out
