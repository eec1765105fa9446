"""The random actions of a run's warm-up (the first ``TrainConfig.learning_starts`` joint
steps, before the first gradient step), in the learners' scaled coordinates [-1, 1].

Why not SB3's uniform draw over the whole Box: the driver's acceleration range [-5, 3] m/s^2
is lopsided, so a uniform draw brakes by 1 m/s^2 on average. From CQUT-PVI's start states
(a vehicle at 1-5 m/s, 8-22 m out) such a warm-up stops the car in nearly every episode:
no warm-up episode of an NC run arrived, its critic never saw an arrival, and the trained
driver stood until the time limit (success 0 at 300k steps, both seeds). Drawn over the part
of the range symmetric about 0 (``neutral``), the same run reached 95 % in 50k steps
(docs/training.md "Warm-up actions"). A range that does not span 0 (the pedestrian's speed,
[0, 2.5] m/s) and a symmetric one (heading change, gaze) are drawn as before.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def warmup_bounds(space: gym.spaces.Box, warmup: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the uniform warm-up draw of each action dimension, scaled as SB3 scales
    the Box (-1 at its low end, 1 at its high end). ``box``: the whole Box; ``neutral``: the
    part symmetric about a physical 0 where the Box spans 0, else the whole Box."""
    low, high = np.asarray(space.low, dtype=float), np.asarray(space.high, dtype=float)
    if warmup == "box":
        return -np.ones_like(low), np.ones_like(high)
    if warmup != "neutral":
        raise ValueError(f"warm-up must be 'box' or 'neutral', got {warmup!r}")
    spans = (low < 0.0) & (high > 0.0)
    m = np.minimum(-low, high)
    lo, hi = np.where(spans, -m, low), np.where(spans, m, high)

    def scale(p: np.ndarray) -> np.ndarray:
        return 2.0 * (p - low) / (high - low) - 1.0

    return scale(lo), scale(hi)


def draw_warmup(rng: np.random.Generator, bounds: tuple[np.ndarray, np.ndarray], n: int) -> np.ndarray:
    """(n, dim) scaled warm-up actions. The whole Box is the call of before (``uniform(-1, 1)``),
    so a ``box`` run draws the same numbers bit for bit; either draws n * dim doubles."""
    lo, hi = bounds
    if np.all(lo == -1.0) and np.all(hi == 1.0):
        return rng.uniform(-1.0, 1.0, (n, len(lo)))
    return rng.uniform(lo, hi, (n, len(lo)))
