"""Ballistic walking steps and walking effort (paper, "Ballistic walking speed control"
and "Walking effort").

Each step is ballistic: once started, it applies a fixed acceleration
``(v_target - v_start) / T_step`` for the step duration ``T_step`` and cannot be
re-targeted. Step length follows Grieve (1968), ``s = v^0.42`` (m, v in m/s), hence
``T_step = s / v = v^-0.58`` (s). The effort of a step is the Carlisle (2023)
pendulum push-off per unit mass, ``U = (v- cos 2θ - v+)^2 / (2 sin^2 2θ)`` (J/kg),
where 2θ is the angle between the legs.

Decisions where the paper is silent (docs/design.md "Open decisions"):

- ``T_step`` diverges at v -> 0, so the speed used in it is the NEW step's target
  speed bounded below by ``V_MIN = 0.5 m/s``: a step from or to standstill lasts
  ``0.5^-0.58 = 1.49 s``. The target (not the start) speed is used because the
  step being planned is the one that ends at that speed.
- 2θ is derived from the step length and a leg length ``LEG_LENGTH = 0.9 m``
  (hip height of an adult): two legs of length L spanning a step s form an
  isosceles triangle, so ``sin θ = s / (2L)``; ``s/(2L)`` is capped at 0.95 to keep
  the geometry valid. It uses the same bounded target speed as ``T_step``.
  Note that U is minimal not at v+ = v- but at v+ = v- cos 2θ: the heel-strike
  collision itself slows the walker, so mild slowing is cheaper than holding
  speed and U grows with |dv| only for speeding up or for slowing past that point.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pedmujoco.tools.numeric import HALF, ZERO, any_true, clip, const
from pedmujoco.tools.state_dict import get_arrays, set_arrays

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

V_MIN = 0.5  # m/s, lower bound on the speed used in T_step and 2θ
LEG_LENGTH = 0.9  # m, leg length used to derive the leg angle 2θ
MAX_HALF_STEP_RATIO = 0.95  # cap on s / (2L) so that asin stays defined
STEP_EXPONENT = 0.42  # Grieve (1968): step length s = v^0.42
END_TOL = 1e-9  # s; a step with less time left than this has ended (float rounding)
_END_TOL = const(END_TOL)  # the same, for the per-step arithmetic (pedmujoco.tools.numeric)


def step_duration(v: npt.ArrayLike, v_min: float = V_MIN) -> FloatArray:
    """Step duration T_step = max(v, v_min)^-0.58 (s), v in m/s; finite at v = 0."""
    return np.maximum(np.asarray(v, dtype=float), v_min) ** (STEP_EXPONENT - 1.0)


def step_length(v: npt.ArrayLike) -> FloatArray:
    """Step length s = v^0.42 (m), v in m/s (Grieve 1968)."""
    return np.maximum(np.asarray(v, dtype=float), 0.0) ** STEP_EXPONENT


def leg_angle(v: npt.ArrayLike, leg_length: float = LEG_LENGTH,
              v_min: float = V_MIN) -> FloatArray:
    """Angle between the legs, 2θ = 2 asin(min(s / (2L), 0.95)) (rad).

    s = step_length(max(v, v_min)); the legs of length L and the step s form an
    isosceles triangle. About 1.39 rad (80 deg) at 1.4 m/s with L = 0.9 m.
    """
    s = step_length(np.maximum(np.asarray(v, dtype=float), v_min))
    return 2.0 * np.arcsin(np.minimum(s / (2.0 * leg_length), MAX_HALF_STEP_RATIO))


def walking_effort(v_minus: npt.ArrayLike, v_plus: npt.ArrayLike,
                   two_theta: npt.ArrayLike) -> FloatArray:
    """Push-off effort of one step per unit mass, U = (v- cos 2θ - v+)^2 / (2 sin^2 2θ) (J/kg).

    From v+ = v- cos 2θ + sqrt(2U) sin 2θ (Carlisle 2023): the push-off must make
    up for the collision loss and any speed change. Speeds in m/s, 2θ in rad.
    """
    tt = np.asarray(two_theta, dtype=float)
    return ((np.asarray(v_minus, dtype=float) * np.cos(tt) - np.asarray(v_plus, dtype=float))
            ** 2 / (2.0 * np.sin(tt) ** 2))


class BallisticGait:
    """Walking speed of N pedestrians driven by steps, vectorised.

    State (all shape (N,)): ``speed`` (m/s), ``step_target`` (m/s),
    ``step_accel`` (m/s^2), ``step_time_left`` (s).

    Semantics of ``command``:

    - ballistic envs: if no step is in progress a new step starts towards
      ``v_target`` (duration ``step_duration(v_target)``, fixed acceleration);
      mid-step the command is ignored. Effort U(speed, v_target, 2θ(v_target))
      is charged once, when the step starts. If a step ends inside an
      ``advance`` interval the speed holds at its target until the next command.
    - non-ballistic envs (NC/VC variants): the speed is set to ``v_target`` at once
      and every call counts as a new "step" lasting one control period ``dt``.
      So that the effort rate per second matches ballistic walking, its effort
      is prorated: U(speed, v_target, 2θ) * dt / T_step(v_target). The paper's
      non-motor variants have no walking effort; the env may ignore it.
    """

    def __init__(self, n_envs: int, dt: float = 0.1, v_min: float = V_MIN,
                 leg_length: float = LEG_LENGTH) -> None:
        self.n_envs = int(n_envs)
        self.dt = float(dt)  # s, control period, used only for non-ballistic effort
        self._dt = const(self.dt)
        self.v_min = float(v_min)  # m/s
        self.leg_length = float(leg_length)  # m
        self.speed: FloatArray = np.zeros(self.n_envs)
        self.step_target: FloatArray = np.zeros(self.n_envs)
        self.step_accel: FloatArray = np.zeros(self.n_envs)
        self.step_time_left: FloatArray = np.zeros(self.n_envs)

    STATE = ("speed", "step_target", "step_accel", "step_time_left")
    """The arrays that make up the gait's state (checkpoints save exactly these)."""

    def state_dict(self) -> dict[str, FloatArray]:
        return get_arrays(self, self.STATE)

    def load_state_dict(self, state: Mapping[str, FloatArray]) -> None:
        set_arrays(self, self.STATE, state, "BallisticGait")

    def reset(self, idx: npt.NDArray[np.intp] | npt.NDArray[np.bool_] | slice,
              speed: float | FloatArray) -> None:
        """Set the selected envs (bool mask or indices) to ``speed`` (m/s) with no step running."""
        self.speed[idx] = speed
        self.step_target[idx] = speed
        self.step_accel[idx] = 0.0
        self.step_time_left[idx] = 0.0

    @property
    def in_step(self) -> BoolArray:
        """Envs where a ballistic step is still running."""
        return self.step_time_left > _END_TOL

    def command(self, v_target: npt.ArrayLike,
                ballistic: npt.ArrayLike,
                with_effort: bool = True) -> tuple[BoolArray, FloatArray]:
        """Ask for a new speed (m/s, clipped at 0) in every env.

        Returns:
            new_step: (N,) bool, envs where a new step started on this call.
            effort: (N,) J/kg, the effort U of each new step, 0 elsewhere (all 0 when
                ``with_effort`` is False, for variants that charge no effort).
        """
        v_t = np.maximum(v_target, ZERO)
        if v_t.shape != (self.n_envs,):
            v_t = np.broadcast_to(v_t, (self.n_envs,))
        ball = np.asarray(ballistic, dtype=bool)
        if ball.shape != (self.n_envs,):
            ball = np.broadcast_to(ball, (self.n_envs,))
        start_b = ball & ~self.in_step
        instant = ~ball
        new_step = start_b | instant
        if not any_true(new_step):  # every env mid-step: nothing changes (the common case)
            return new_step, np.zeros(self.n_envs)
        any_start, any_instant = any_true(start_b), any_true(instant)
        if any_start or with_effort:
            t_step = step_duration(v_t, self.v_min)
        if with_effort:
            u = walking_effort(self.speed, v_t, leg_angle(v_t, self.leg_length, self.v_min))
            effort = np.where(start_b, u, 0.0) + np.where(instant, u * self.dt / t_step, 0.0)
        else:
            effort = np.zeros(self.n_envs)

        if any_start:  # ballistic start: fixed acceleration for the whole step
            self.step_accel = np.where(start_b, (v_t - self.speed) / t_step, self.step_accel)
            self.step_time_left = np.where(start_b, t_step, self.step_time_left)
        self.step_target = np.where(new_step, v_t, self.step_target)
        if any_instant:  # non-ballistic: speed at once, no step running
            self.speed = np.where(instant, v_t, self.speed)
            self.step_accel = np.where(instant, ZERO, self.step_accel)
            self.step_time_left = np.where(instant, ZERO, self.step_time_left)
        return new_step, effort

    def advance(self, dt: float) -> FloatArray:
        """Integrate speed over ``dt`` (s); return the distance walked (m) in each env.

        Exact for piecewise-constant acceleration: the step acceleration applies
        for min(step_time_left, dt), then the speed holds at the step target.
        """
        dt_a = self._dt if dt == self.dt else const(dt)
        left = self.step_time_left
        t_acc = clip(left, ZERO, dt_a)  # s of acceleration in this interval
        if not any_true(t_acc):  # no step running (always so without ballistic gait)
            return self.speed * dt_a
        ends = (left > _END_TOL) & (left <= dt_a + _END_TOL)  # a running step ends in this interval
        v_end_acc = self.speed + self.step_accel * t_acc
        v_end_acc = np.where(ends, self.step_target, v_end_acc)  # exact at step end
        dist = (HALF * (self.speed + v_end_acc) * t_acc  # trapezoid during acceleration
                + v_end_acc * (dt_a - t_acc))  # then constant speed
        self.speed = v_end_acc
        self.step_time_left = np.where(ends, ZERO, np.maximum(left - dt_a, ZERO))
        self.step_accel = np.where(ends, ZERO, self.step_accel)
        return dist
