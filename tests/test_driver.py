"""Tests of the driver's acceleration low-pass and vehicle kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.humans.driver import integrate_vehicle, lowpass_accel


def test_lowpass_hand_value() -> None:
    # a_prev = 1, target = -3, w = 4: 1 + (-3 - 1) / 4 = 0
    assert lowpass_accel(1.0, -3.0, 4.0) == 0.0


def test_w_one_is_instantaneous() -> None:
    out = lowpass_accel(np.array([0.5, -2.0, 3.0]), np.array([-5.0, 1.0, 0.0]), 1.0)
    np.testing.assert_array_equal(out, [-5.0, 1.0, 0.0])


@pytest.mark.parametrize("w", [1.0, 2.0, 5.0, 10.0])
def test_step_response_covers_geometric_fraction(w: float) -> None:
    # from 0 towards a target of -4 m/s^2: after n steps a_n = -4 * (1 - (1 - 1/w)^n)
    # e.g. w = 2, n = 3: -4 * (1 - 0.125) = -3.5
    a = 0.0
    for n in range(1, 16):
        a = float(lowpass_accel(a, -4.0, w))
        assert a == pytest.approx(-4.0 * (1.0 - (1.0 - 1.0 / w) ** n), rel=1e-12, abs=1e-15)
        if w == 2.0 and n == 3:
            assert a == -3.5


def test_per_env_w_and_invalid_w() -> None:
    out = lowpass_accel(np.zeros(2), np.array([2.0, 2.0]), np.array([1.0, 4.0]))
    np.testing.assert_allclose(out, [2.0, 0.5])  # 0 + 2/1, 0 + 2/4
    with pytest.raises(ValueError):
        lowpass_accel(0.0, 1.0, 0.5)


def test_integrate_vehicle_moves_towards_minus_x() -> None:
    # x = 20, v = 10, a = -2, dt = 0.1: dx = 10*0.1 - 0.5*2*0.01 = 0.99; v = 9.8
    x, v = integrate_vehicle(20.0, 10.0, -2.0, 0.1)
    assert x == pytest.approx(19.01, rel=1e-12)
    assert v == pytest.approx(9.8, rel=1e-12)


def test_vehicle_stops_exactly_and_never_reverses() -> None:
    # v = 0.3, a = -5: stops after 0.06 s < 0.1 s, having moved 0.3^2 / 10 = 0.009 m
    x, v = integrate_vehicle(np.array([5.0, 5.0]), np.array([0.3, 0.0]),
                             np.array([-5.0, -5.0]), 0.1)
    np.testing.assert_allclose(x, [4.991, 5.0], rtol=1e-12)
    np.testing.assert_array_equal(v, [0.0, 0.0])
    # from standstill with positive acceleration it drives off towards -x
    x2, v2 = integrate_vehicle(0.0, 0.0, 2.0, 0.1)
    assert x2 == pytest.approx(-0.01) and v2 == pytest.approx(0.2)
