"""What each agent perceives of the other: the ``Percept``, the true positions and velocities
it is drawn around, and the eq. (1) [x eq. (2)] observation sd; pure functions of the state
records.

Why apart from the step: the perception model (which sd, which observer) is the paper's
human constraint and has its own tests (tests/test_initial_belief.py,
tests/test_start_belief.py); ``BatchSim._perceive`` only chooses truth, raw observation or
Kalman belief by the variant, and the batched reset (``sim/batch_reset.py``) uses the same
functions for many episodes at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pedmujoco.humans.perception import BatchKalman
from pedmujoco.humans.vision import acuity_noise_factor, eccentricity_deg, position_noise_sd
from pedmujoco.tools.numeric import const
from pedmujoco.world.state import PedState, VehState

_MIN_SD = const(1e-3)  # m, floor on the observation noise so the Kalman update stays regular


class Percept(NamedTuple):
    """What the agents currently perceive of each other, columns as in ``PERCEIVED``.

    Without visual noise it is the truth (variances 0); with noise alone, the raw
    observation, its variance, and the true velocity; with Kalman perception, the
    beliefs' means and variances.
    """

    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray  # (N, 3) m/s, along +x / +y (an approaching vehicle has vel < 0)
    pos_var: np.ndarray  # (N, 3) m^2
    vel_var: np.ndarray  # (N, 3) (m/s)^2

    # Views by agent (traces, tests and views read these).
    @property
    def veh_x_est(self) -> np.ndarray:
        """(N,) m: the pedestrian's belief of the vehicle's x."""
        return self.pos[:, 0]

    @property
    def veh_speed_est(self) -> np.ndarray:
        """(N,) m/s, >= 0 when approaching: the pedestrian's belief of the vehicle's speed
        (the feature ``veh_speed_est``; the percept holds the velocity along +x)."""
        return -self.vel[:, 0]

    @property
    def veh_x_var(self) -> np.ndarray:
        return self.pos_var[:, 0]

    @property
    def veh_speed_var(self) -> np.ndarray:
        """(N,) (m/s)^2: the variance of ``veh_speed_est``."""
        return self.vel_var[:, 0]

    @property
    def ped_est(self) -> np.ndarray:
        """(N, 4): the driver's belief of the pedestrian's x, y (m), vx, vy (m/s)."""
        return np.concatenate([self.pos[:, 1:], self.vel[:, 1:]], axis=1)

    @property
    def ped_var(self) -> np.ndarray:
        """(N, 4): the variances of ``ped_est`` (m^2, (m/s)^2)."""
        return np.concatenate([self.pos_var[:, 1:], self.vel_var[:, 1:]], axis=1)


def true_positions(ped: PedState, veh: VehState) -> np.ndarray:
    """(N, 3) m, columns as PERCEIVED."""
    return np.array((veh.x, ped.x, ped.y)).T


def true_velocities(ped: PedState, veh: VehState, ped_speed: np.ndarray) -> np.ndarray:
    """(N, 3) m/s, columns as PERCEIVED (the vehicle moves towards -x)."""
    s, h = ped_speed, ped.heading
    return np.array((-veh.speed, s * np.sin(h), s * np.cos(h))).T


def observation_sd(ped: PedState, veh: VehState, nu: np.ndarray, eye_height: np.ndarray,
                   acuity: bool) -> np.ndarray:
    """Eq. (1) [x eq. (2) for the pedestrian]: sd (m) of each observed coordinate, (N, 3).

    Both observers in one call, as rows (pedestrian, driver) of ``nu`` (rad) and
    ``eye_height`` (m, (observer, 1)): the pedestrian sees the vehicle's distance to the
    crossing point along x, the driver the pedestrian's along y, and the driver's sd
    applies to both of the pedestrian's coordinates.
    """
    d = np.hypot(ped.x - veh.x, ped.y - veh.y)
    d_long = np.abs(np.array((veh.x, ped.y)))
    sd = position_noise_sd(d_long, d, eye_height, nu)  # (observer, N)
    sd_ped, sd_drv = sd
    if acuity:
        ecc = eccentricity_deg(ped.x, ped.y, ped.heading + ped.gaze, veh.x, veh.y)
        sd_ped = sd_ped * acuity_noise_factor(ecc)
    return np.maximum(np.array((sd_ped, sd_drv, sd_drv)).T, _MIN_SD)


def belief_percept(b: BatchKalman) -> Percept:
    return Percept(b.pos, b.vel, b.pos_var, b.vel_var)
