"""Tests of ballistic steps and walking effort, in physical terms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pedmujoco.humans.walking import (
    BallisticGait,
    leg_angle,
    step_duration,
    step_length,
    walking_effort,
)

speeds = st.floats(min_value=0.05, max_value=2.5)
angles = st.floats(min_value=0.2, max_value=2.5)  # rad, 2θ


def test_step_duration_and_length_hand_values() -> None:
    # 1.4^-0.58 = exp(-0.58 ln 1.4) = exp(-0.58 * 0.336472) = exp(-0.195154) = 0.822708 s
    assert step_duration(1.4) == pytest.approx(0.822708, rel=1e-6)
    # 1.4^0.42 = exp(0.42 * 0.336472) = exp(0.141318) = 1.151791 m
    assert step_length(1.4) == pytest.approx(1.151791, rel=1e-6)
    # step length / duration is the speed: 1.151791 / 0.822708 = 1.4
    assert step_length(1.4) / step_duration(1.4) == pytest.approx(1.4, rel=1e-12)


def test_step_duration_finite_at_standstill() -> None:
    # v = 0 is bounded by v_min = 0.5: 0.5^-0.58 = exp(0.58 ln 2) = exp(0.402018) = 1.494849 s
    assert step_duration(0.0) == pytest.approx(1.494849, rel=1e-6)
    assert step_duration(0.0) == step_duration(0.3)  # everything below v_min alike
    assert step_duration(0.0, v_min=1.0) == 1.0


def test_leg_angle_hand_values() -> None:
    # v = 1.4, L = 0.9: s / 2L = 1.151791 / 1.8 = 0.639884; 2 asin(0.639884) = 2 * 0.694347
    assert leg_angle(1.4) == pytest.approx(1.388695, rel=1e-5)
    # cap: L = 0.5, v = 2: s = 2^0.42 = 1.3379, s / 2L = 1.34 > 0.95 -> 2 asin(0.95) = 2.506472
    assert leg_angle(2.0, leg_length=0.5) == pytest.approx(2.506472, rel=1e-6)
    # below v_min the angle is that of v_min
    assert leg_angle(0.0) == leg_angle(0.5)


def test_walking_effort_hand_value() -> None:
    # 2θ = 60 deg: cos = 0.5, sin^2 = 0.75; U(1.0, 1.5) = (0.5 - 1.5)^2 / (2 * 0.75) = 2/3 J/kg
    assert walking_effort(1.0, 1.5, np.pi / 3) == pytest.approx(2.0 / 3.0, rel=1e-12)
    # standing still costs nothing
    assert walking_effort(0.0, 0.0, np.pi / 3) == 0.0


@settings(max_examples=60, deadline=None)
@given(v=speeds, tt=angles)
def test_steady_walking_costs_effort(v: float, tt: float) -> None:
    # holding speed must make up the heel-strike collision loss: U(v, v) > 0
    assert walking_effort(v, v, tt) > 0.0


@settings(max_examples=60, deadline=None)
@given(v=speeds, tt=angles, dv1=st.floats(0.0, 1.0), dv2=st.floats(0.0, 1.0))
def test_effort_grows_with_speed_change(v: float, tt: float, dv1: float, dv2: float) -> None:
    small, large = sorted((dv1, dv2))
    # speeding up: more |dv|, more effort
    assert walking_effort(v, v + large, tt) >= walking_effort(v, v + small, tt)
    # slowing down: more effort once past the collision-only speed v cos 2θ
    floor = v * (1.0 - np.cos(tt))  # |dv| at which U is zero
    # (to rounding: at the zero of U, |dv| apart by 1 ulp gives values ~1e-32 J/kg apart either way)
    assert walking_effort(v, v - floor - large, tt) >= walking_effort(v, v - floor - small, tt) - 1e-12


def test_ballistic_step_cannot_be_retargeted_and_reaches_target() -> None:
    gait = BallisticGait(1)
    gait.reset([0], 1.0)
    new, effort = gait.command(np.array([1.4]), np.array([True]))
    assert new[0] and effort[0] == pytest.approx(walking_effort(1.0, 1.4, leg_angle(1.4))[()])
    t_step = step_duration(1.4)  # 0.822708 s; accel = 0.4 / 0.822708 = 0.486199 m/s^2
    assert t_step == pytest.approx(0.822708, rel=1e-6)
    assert gait.step_accel[0] == pytest.approx(0.4 / 0.822708, rel=1e-6)
    dist = gait.advance(0.1)[0]
    assert gait.speed[0] == pytest.approx(1.0 + 0.486199 * 0.1, rel=1e-6)
    # mid-step: asking to stop does nothing, and costs nothing
    total = dist
    for _ in range(8):
        new, effort = gait.command(np.array([0.0]), np.array([True]))
        assert not new[0] and effort[0] == 0.0
        total += gait.advance(0.1)[0]
    # 0.9 s > T_step: the step has reached its target exactly
    assert gait.speed[0] == 1.4
    # distance = trapezoid over the step + constant speed afterwards:
    # (1.0 + 1.4) / 2 * 0.822708 + 1.4 * (0.9 - 0.822708) = 0.987250 + 0.108209 = 1.095459 m
    assert total == pytest.approx(1.095459, rel=1e-6)
    # the step is over, so the stop command now starts a new step
    new, _ = gait.command(np.array([0.0]), np.array([True]))
    assert new[0] and gait.step_target[0] == 0.0


def test_step_distance_is_trapezoid_in_one_advance() -> None:
    gait = BallisticGait(1)
    gait.reset([0], 1.2)
    gait.command(np.array([0.6]), np.array([True]))
    t_step = float(step_duration(0.6))  # 0.6^-0.58 = 1.345 s
    half = gait.advance(t_step / 2)[0]
    assert gait.speed[0] == pytest.approx(0.9, rel=1e-12)  # midway speed
    assert half == pytest.approx((1.2 + 0.9) / 2 * t_step / 2, rel=1e-12)
    rest = gait.advance(t_step / 2)[0]
    assert gait.speed[0] == 0.6
    assert half + rest == pytest.approx((1.2 + 0.6) / 2 * t_step, rel=1e-12)


def test_non_ballistic_speed_changes_at_once() -> None:
    gait = BallisticGait(2, dt=0.1)
    gait.reset(np.array([True, True]), 1.0)
    ballistic = np.array([True, False])
    gait.command(np.array([1.4, 1.4]), ballistic)
    gait.advance(0.1)
    # env 1 already at 1.4, env 0 only 0.1 s into its step
    assert gait.speed[1] == 1.4 and gait.speed[0] < 1.1
    new, effort = gait.command(np.array([0.2, 0.2]), ballistic)
    np.testing.assert_array_equal(new, [False, True])  # non-ballistic re-targets mid-"step"
    assert gait.speed[1] == 0.2
    d = gait.advance(0.1)
    assert d[1] == pytest.approx(0.02, rel=1e-12)  # 0.2 m/s for 0.1 s
    # non-ballistic effort is prorated to one control period of a step
    tt = leg_angle(0.2)
    assert effort[1] == pytest.approx(walking_effort(1.4, 0.2, tt)[()] * 0.1 / step_duration(0.2))
    assert effort[0] == 0.0


def test_effort_charged_once_per_step_over_steady_walking() -> None:
    gait = BallisticGait(1)
    gait.reset([0], 1.4)
    total, steps = 0.0, 0
    for _ in range(100):  # 10 s of steady walking at 1.4 m/s, T_step = 0.8227 s
        new, effort = gait.command(np.array([1.4]), np.array([True]))
        total += effort[0]
        steps += int(new[0])
        gait.advance(0.1)
    # a step lasts 0.82 s but can only start on a 0.1 s command, so one every 0.9 s
    assert steps == 12  # starts at 0, 0.9, ..., 9.9 s
    assert total == pytest.approx(12 * walking_effort(1.4, 1.4, leg_angle(1.4))[()])
