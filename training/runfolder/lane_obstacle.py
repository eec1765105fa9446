"""A synthetic context pedestrian who crosses the driving lane and stands in it for a while:
the case a driver trained on the data's crowd alone never learns (issue 31).

Why: on DUT's segments a replayed pedestrian rarely stays in the lane ahead of the vehicle
(the real driver's car was there, and people stepped aside), so a driver trained with
``--context-k 8`` on them reached 95 % success yet drove into a pedestrian standing 8-25 m
ahead in every probe episode (``bench/context_stop.py``; docs/training.md "Training with
context"). Episodes on the empty road may therefore carry one such pedestrian
(``TrainConfig.context_obstacles``): near the crossing, walking across at a human pace,
stopping in the lane for up to ``DWELL_MAX_S``, then walking on. Its draws come from the
episode's generator in a fixed order (:func:`lane_obstacle`); the driver perceives it like
any context pedestrian (its noise drawn by ``draw_episode`` after everything else).
"""

from __future__ import annotations

import numpy as np

from pedmujoco.world.context import KIND_PED, ContextReplay
from pedmujoco.world.geometry import SiteGeometry

X_RANGE = (-2.0, 8.0)  # m along the road: about the crossing, up to 8 m on the vehicle's side of it
SPEED_RANGE = (0.5, 1.5)  # m/s, walking across
START_RANGE = (0.0, 4.0)  # s, when it steps off the kerb
DWELL_MAX_S = 12.0  # s, the longest it stands in the lane
KERB_OFFSET = 1.0  # m, it starts and ends this far beyond the kerbs


def lane_obstacle(rng: np.random.Generator, dt: float, n_steps: int, g: SiteGeometry) -> ContextReplay:
    """One pedestrian over ``n_steps`` grid times ``k * dt`` (s). Draws, in order: its x (m),
    the side it comes from, its walking speed (m/s), when it steps off (s), where in the lane
    it stops (y, m) and for how long (s)."""
    x0 = rng.uniform(*X_RANGE)
    side = -1.0 if rng.random() < 0.5 else 1.0  # -1: from the near pavement, +1: from the far one
    speed = rng.uniform(*SPEED_RANGE)
    t0 = rng.uniform(*START_RANGE)
    y_stop = rng.uniform(g.lane_near_y, g.lane_far_y)
    dwell = rng.uniform(0.0, DWELL_MAX_S)
    near, far = g.kerb_near_y - KERB_OFFSET, g.kerb_far_y + KERB_OFFSET  # m, where it starts or ends
    y_from, y_to = (near, far) if side < 0 else (far, near)
    t = np.arange(n_steps) * dt  # s
    to_stop = abs(y_stop - y_from) / speed  # s, kerb to the stopping point
    walked = np.clip(t - t0, 0.0, to_stop) + np.clip(t - t0 - to_stop - dwell, 0.0, None)  # s walking
    y = y_from - side * np.minimum(walked * speed, far - near)
    pos = np.stack([np.full(n_steps, x0), y], axis=1)[:, None, :]
    return ContextReplay.make([KIND_PED], pos, dt)
