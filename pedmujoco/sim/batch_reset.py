"""Batched reset: start many episodes of a :class:`~pedmujoco.sim.batch.BatchSim` in one call.

Why: ``BatchSim.reset_one`` is per-episode numpy on size-1 arrays, and with Kalman
perception it recomputes eq. (1) for the whole batch at every call, so resetting N
episodes one by one costs O(N^2). The rollout evaluator resets every episode of a
fitting objective (1,335 for the 89 DUT pairs) before each call, and that was half
the objective's time.

Contract: ``reset_many(sim, idx, draws)`` leaves ``sim`` in exactly the state that
``for i, d in zip(idx, draws): sim.reset_one(i, d)`` leaves it in, bit for bit (the same
elementwise arithmetic on the same draws; tests/test_batch_reset.py). The draws are
made by the caller, one generator per episode (``draw_episode``), so the seeding
contract of fitting/evaluation/rollout.py is unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from pedmujoco.humans.vision import fixation_gaze
from pedmujoco.sim.batch import BatchSim
from pedmujoco.sim.config import EpisodeDraws
from pedmujoco.sim.perceive import belief_percept, true_positions, true_velocities
from pedmujoco.sim.rows import EPISODE_ROWS
from pedmujoco.world import zones
from pedmujoco.world.context import ContextReplay

_START_FIELDS = ("ped_x", "ped_y", "ped_speed", "ped_heading", "veh_x", "veh_speed", "veh_accel")


def reset_many(sim: BatchSim, idx: npt.ArrayLike, draws: Sequence[EpisodeDraws],
               contexts: Sequence[ContextReplay | None] | None = None) -> None:
    """Start episodes ``idx`` (distinct indices into the batch) from ``draws``, one each, each
    replaying its ``contexts`` entry (runs with context; ``BatchSim.load_context``)."""
    rows = np.asarray(idx, dtype=np.intp).reshape(-1)
    if len(rows) != len(draws) or (contexts is not None and len(contexts) != len(draws)):
        raise ValueError(f"reset_many: {len(rows)} indices but {len(draws)} draws"
                         + (f" and {len(contexts)} contexts" if contexts is not None else ""))
    if len(rows) == 0:
        return
    if len(np.unique(rows)) != len(rows) or rows.min() < 0 or rows.max() >= sim.n:
        raise ValueError(f"reset_many: indices must be distinct and in [0, {sim.n}), got {rows.tolist()}")
    start = np.array([[getattr(d.start, f) for f in _START_FIELDS] for d in draws], dtype=float)
    ped_x, ped_y, ped_speed, ped_heading, veh_x, veh_speed, veh_accel = start.T
    cfg = sim.cfg
    sim.t[rows] = 0.0
    sim.steps[rows] = 0
    sim.ped.x[rows], sim.ped.y[rows], sim.ped.heading[rows] = ped_x, ped_y, ped_heading
    sim.veh.x[rows], sim.veh.y[rows] = veh_x, 0.0
    if sim.variant.acuity and cfg.initial_belief == "fixation":
        # Scalar math per episode, as reset_one does, so the gaze is the same to the bit.
        sim.ped.gaze[rows] = [fixation_gaze(float(a), float(b), float(h), float(x), 0.0, cfg.gaze_max)
                          for a, b, h, x in zip(ped_x, ped_y, ped_heading, veh_x, strict=True)]
    else:
        sim.ped.gaze[rows] = 0.0
    sim.veh.speed[rows], sim.veh.accel[rows], sim.veh.target[rows] = veh_speed, veh_accel, veh_accel
    for a in (sim.ped.done, sim.veh.done, sim.ended, sim.collided, sim.veh.nonyield_given):
        a[rows] = False
    sim.veh.in_zone[rows] = zones.veh_in_nonyield_zone(veh_x, cfg.geometry, cfg.dims)
    sim.episode[:, rows] = _episode_values(draws)
    sim.noise_z[rows] = np.stack([d.noise_z for d in draws])
    sim.gait.reset(rows, ped_speed)
    if sim.variant.kalman:
        _reset_beliefs(sim, rows, np.stack([d.belief_z for d in draws]))
    else:  # the percept is a function of the state (and of noise_z[i, 0] at step 0)
        sim._perceive(context=False)
    for i, d, ctx in zip(rows, draws, contexts if contexts is not None else [None] * len(draws), strict=True):
        sim.load_context(int(i), d, ctx)


def _row_source(name: str) -> tuple[int, str]:
    """Where ``EpisodeDraws.value(name)`` reads ``name``: 0 population mu, 1 sigma, 2 individual."""
    for k, prefix in enumerate(("mu_", "sigma_")):
        if name.startswith(prefix):
            return k, name[len(prefix):]
    return 2, name


_ROW_SOURCES = tuple(_row_source(name) for name in EPISODE_ROWS)


def _episode_values(draws: Sequence[EpisodeDraws]) -> np.ndarray:
    """(len(EPISODE_ROWS), k): ``d.value(name)`` for every row and draw, the name parsed once
    per row instead of once per row and episode (a tenth of the objective's time)."""
    out = np.empty((len(EPISODE_ROWS), len(draws)))
    for j, d in enumerate(draws):
        tables = (d.population.mu, d.population.sigma, d.individual)
        out[:, j] = [tables[k][key] for k, key in _ROW_SOURCES]
    return out


def _reset_beliefs(sim: BatchSim, rows: np.ndarray, bz: np.ndarray) -> None:
    """``BatchSim._reset_belief`` for many rows: eq. (1) once for the batch, not per episode."""
    c = sim.cfg
    pos_sd = sim._observation_sd()[rows]
    vel_sd = np.array([c.veh_speed_belief_sd, c.ped_speed_belief_sd, c.ped_speed_belief_sd])
    # bz columns: vehicle x, vehicle speed, pedestrian x, y, vx, vy
    z_pos, z_vel = bz[:, [0, 2, 3]], bz[:, [1, 4, 5]]
    mean = np.concatenate([true_positions(sim.ped, sim.veh)[rows] + pos_sd * z_pos,
                           true_velocities(sim.ped, sim.veh, sim.gait.speed)[rows] + vel_sd * z_vel], axis=1)
    var = np.concatenate([pos_sd, np.broadcast_to(vel_sd, pos_sd.shape)], axis=1) ** 2
    cov = np.zeros((len(rows), 6, 6))
    cov[:, np.arange(6), np.arange(6)] = var
    sim.belief.reset(rows, mean, cov)
    sim.percept = belief_percept(sim.belief)
