"""A finished agent continued at its last velocity, so that a rollout covers the real horizon.

Why: after an agent reaches its goal the simulator stops moving it, while the real agent
keeps going; the scores compare whole trajectories, so the evaluator continues a
finished agent at its last velocity (``rollout(..., continue_after_goal=True)``); a
collision freezes both. In place on the recorded arrays, after the rollout's loop.
"""

from __future__ import annotations

import numpy as np


def continue_at_constant_velocity(x: np.ndarray, y: np.ndarray, speed: np.ndarray,
                                   heading: np.ndarray | None, live: np.ndarray, frozen: np.ndarray,
                                   dt: float) -> None:
    """In place: samples after the agent's last live sample move at its last velocity.

    ``heading=None`` means the agent moves along -x (the vehicle)."""
    m, t = x.shape
    done = ~live & ~frozen
    rows = np.nonzero(done.any(axis=1))[0]
    if not len(rows):
        return
    # All rows at once, each element's arithmetic as a row-by-row loop would do it (the
    # trigonometry per row, as scalars: numpy's vector sin may round differently).
    k0 = np.maximum(np.argmax(~live[rows], axis=1) - 1, 0)  # last live sample of each row
    d = done[rows]
    tau = (np.arange(t)[None, :] - k0[:, None]) * dt
    s0 = speed[rows, k0]
    if heading is None:
        x[rows] = np.where(d, x[rows, k0][:, None] - s0[:, None] * tau, x[rows])
    else:
        h0 = heading[rows, k0]
        sin = np.array([np.sin(h) for h in h0.tolist()])
        cos = np.array([np.cos(h) for h in h0.tolist()])
        x[rows] = np.where(d, x[rows, k0][:, None] + (s0 * sin)[:, None] * tau, x[rows])
        y[rows] = np.where(d, y[rows, k0][:, None] + (s0 * cos)[:, None] * tau, y[rows])
        heading[rows] = np.where(d, h0[:, None], heading[rows])
    speed[rows] = np.where(d, s0[:, None], speed[rows])
