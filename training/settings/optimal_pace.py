"""The return a learner sees for a steady walk or a steady acceleration, under each time
preference (issue 27; bench/realism_probe.py, docs/realism.md parts (1) and (2)).

Why: what sets a policy's pace is the return its learner maximises, which is the
*discounted* sum of the rewards it stores (training.settings.time_preference), not the plain sum
the reward's terms suggest. These functions replay the simulator's timing on a 0.1 s grid
(rewards on the step they are paid, walking steps starting only at control steps, the
arrival reward on the step the goal is reached at the simulation time after it), so the
optimum they give is the one a converged policy of that objective should walk or drive
at. They are analytic: no simulator, no policy, microseconds a call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pedmujoco.humans.walking import END_TOL, leg_angle, step_duration, walking_effort
from pedmujoco.task.rewards import RewardConfig
from training.settings.time_preference import learner_rewards

DT = 0.1  # s, the control step
V_GRID = tuple(round(0.5 + 0.05 * i, 2) for i in range(41))  # m/s, 0.5 .. 2.5 (the action range's top)
ACCEL_GRID = tuple(0.25 * i for i in range(13))  # m/s^2, 0 .. 3 (the action range's top)


def learner_return(rewards: np.ndarray, arrive: np.ndarray, gamma: float, preference: str) -> float:
    """Discounted sum (from the episode's first step) of the rewards a learner stores."""
    k = np.arange(len(rewards))
    stored = learner_rewards(preference, gamma, k, rewards, arrive)
    return float(np.sum(np.power(gamma, k) * stored))


def pedestrian_rewards(v: float, w_ped: float, width: float, r: RewardConfig,
                       c_time: float | None = None, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (reward, arrive term) of crossing ``width`` m straight at steady ``v`` m/s.

    Move (dy) every step; effort w_ped U(v, v) at each walking step's onset, a step lasting
    T_step(v) and the next one starting at the first control step after it ends (the
    ballistic gait); the arrival reward on the step the goal is reached."""
    n = max(1, math.ceil(width / (v * dt) - 1e-9))
    period = max(1, math.ceil(float(step_duration(v)) / dt - END_TOL))  # control steps per walking step
    c = r.arrive_time_cost if c_time is None else c_time
    effort = w_ped * float(walking_effort(v, v, leg_angle(v)))
    arrive = np.zeros(n)
    arrive[-1] = r.arrive_base - c * n * dt
    rew = np.full(n, v * dt) + arrive
    rew[::period] -= effort
    return rew, arrive


def driver_rewards(v0: float, dist: float, accel: float, v_max: float, r: RewardConfig,
                   c_time: float | None = None, c_comfort: float = 0.0, dt: float = DT
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (reward, arrive term) of covering ``dist`` m from ``v0`` m/s, accelerating at
    ``accel`` m/s^2 up to ``v_max`` m/s, then cruising; comfort cost c a^2 dt per step."""
    c = r.arrive_time_cost if c_time is None else c_time
    x, v, comfort = 0.0, v0, []
    while x < dist:
        a = min(accel, (v_max - v) / dt) if v < v_max else 0.0
        v += a * dt
        x += v * dt
        comfort.append(c_comfort * a * a * dt)
        if len(comfort) > 10_000:
            raise ValueError(f"driver_rewards: {dist} m at {v0} m/s does not arrive")
    arrive = np.zeros(len(comfort))
    arrive[-1] = r.arrive_base - c * len(comfort) * dt
    return arrive - np.asarray(comfort), arrive


@dataclass(frozen=True)
class Optimum:
    value: float
    """The optimal return."""
    best: float
    """The argmax: a speed (m/s) for the pedestrian, an acceleration (m/s^2) for the driver."""


def pedestrian_optimum(w_ped: float, width: float, gamma: float, preference: str,
                       r: RewardConfig | None = None, c_time: float | None = None,
                       speeds: tuple[float, ...] = V_GRID) -> Optimum:
    """The steady walking speed with the highest learner return."""
    r = r or RewardConfig()
    vals = [learner_return(*pedestrian_rewards(v, w_ped, width, r, c_time), gamma, preference)
            for v in speeds]
    i = int(np.argmax(vals))
    return Optimum(float(vals[i]), float(speeds[i]))


def driver_optimum(v0: float, dist: float, v_max: float, gamma: float, preference: str,
                   r: RewardConfig | None = None, c_time: float | None = None, c_comfort: float = 0.0,
                   accels: tuple[float, ...] = ACCEL_GRID) -> Optimum:
    """The constant acceleration (up to ``v_max``) with the highest learner return."""
    r = r or RewardConfig()
    vals = [learner_return(*driver_rewards(v0, dist, a, v_max, r, c_time, c_comfort), gamma, preference)
            if a > 0 or v0 > 0 else -math.inf for a in accels]
    i = int(np.argmax(vals))
    return Optimum(float(vals[i]), float(accels[i]))


@dataclass(frozen=True)
class Stake:
    """What following a parameter is worth to a learner, in its own return."""

    blind_pace: float
    """The best fixed pace (m/s) or acceleration (m/s^2) for a learner that ignores the parameter."""
    regret: float
    """The most return that fixed choice loses to the optimum over the parameter's values (>= 0)."""
    span: float
    """The optimum's own range over the values (what the parameter moves the best return by)."""


def _minimax(values: np.ndarray, grid: tuple[float, ...]) -> Stake:
    """``values[i, j]``: return at parameter value i and grid point j."""
    loss = values.max(axis=1, keepdims=True) - values  # regret of each fixed choice at each value
    j = int(np.argmin(loss.max(axis=0)))
    best = values.max(axis=1)
    return Stake(float(grid[j]), float(loss[:, j].max()), float(best.max() - best.min()))


def pedestrian_time_stake(w_ped: float, width: float, gamma: float, preference: str,
                          c_times: tuple[float, ...], r: RewardConfig | None = None) -> Stake:
    """Why a policy may ignore ``c_time_ped``: the return a walker blind to it gives up at its
    best fixed speed, over ``c_times`` (minimax regret). A stake of a few tenths against an
    optimum near 40 is below what a SAC critic resolves (docs/training.md)."""
    r = r or RewardConfig()
    vals = np.array([[learner_return(*pedestrian_rewards(v, w_ped, width, r, c), gamma, preference)
                      for v in V_GRID] for c in c_times])
    return _minimax(vals, V_GRID)


def driver_comfort_stake(v0: float, dist: float, v_max: float, gamma: float, preference: str,
                         c_comforts: tuple[float, ...], r: RewardConfig | None = None) -> Stake:
    """The same for the driver's ``c_comfort_veh``: the best fixed acceleration's regret."""
    r = r or RewardConfig()
    accels = tuple(a for a in ACCEL_GRID if a > 0 or v0 > 0)
    vals = np.array([[learner_return(*driver_rewards(v0, dist, a, v_max, r, c_comfort=c), gamma, preference)
                      for a in accels] for c in c_comforts])
    return _minimax(vals, accels)
