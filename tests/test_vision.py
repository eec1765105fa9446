"""Tests of eq. (1) noise and Watson (2014) acuity, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.humans.vision import (
    acuity_noise_factor,
    eccentricity_deg,
    position_noise_sd,
    watson_relative_acuity,
)
from pedmujoco.world.geometry import DRIVER_EYE_HEIGHT, PED_EYE_HEIGHT


def test_eye_heights_are_the_papers() -> None:
    assert PED_EYE_HEIGHT == 1.6
    assert DRIVER_EYE_HEIGHT == 1.2


def test_position_noise_sd_hand_value() -> None:
    # h = 1.6, d = 20, nu = 0.01 rad, d_l = 20:
    # atan(1.6/20) = atan(0.08) = 0.0798300; + 0.01 = 0.0898300; tan(.) = 0.0900724
    # h / (d tan) = 1.6 / (20 * 0.0900724) = 0.888174; sigma = 20 * (1 - 0.888174) = 2.23651
    assert position_noise_sd(20.0, 20.0, 1.6, 0.01) == pytest.approx(2.23651, rel=1e-5)
    # sigma is proportional to |d_l|: half the longitudinal distance, half the sd;
    # the sign of d_l (which side of the crossing) does not matter.
    assert position_noise_sd(-10.0, 20.0, 1.6, 0.01) == pytest.approx(2.23651 / 2, rel=1e-5)


def test_position_noise_zero_without_angular_noise() -> None:
    # nu = 0: tan(atan(h/d)) = h/d so sigma = |d_l| (1 - 1) = 0
    assert position_noise_sd(15.0, 15.0, 1.6, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_noise_grows_steeply_with_distance() -> None:
    # small-angle limit: sigma ~ |d_l| nu d / h, so with d_l = d it grows ~ d^2
    d = np.array([5.0, 10.0, 20.0, 40.0])
    sd = position_noise_sd(d, d, PED_EYE_HEIGHT, 0.005)
    assert np.all(np.diff(sd) > 0)
    assert sd[3] / sd[2] > 3.5  # roughly quadrupling per doubling of distance


def test_guards_keep_noise_finite_and_bounded() -> None:
    # d -> 0 and a huge nu (angle past pi/2) must not produce nan/inf or sd > |d_l|
    sd = position_noise_sd(np.array([3.0, 3.0, 3.0]), np.array([0.0, 1e-9, 3.0]),
                           PED_EYE_HEIGHT, np.array([0.01, 0.01, 2.0]))
    assert np.all(np.isfinite(sd))
    assert np.all(sd >= 0.0) and np.all(sd <= 3.0 + 1e-12)
    assert sd[2] == pytest.approx(3.0, rel=1e-3)  # angle clipped at pi/2: no information


def test_watson_acuity_hand_values() -> None:
    # 10 deg: 0.9729 (1 + 10/1.084)^-2 = 0.9729 / 104.553 = 0.0093053
    #         (1 - 0.9729) exp(-10/7.633) = 0.0271 * 0.26978 = 0.0073110
    #         sqrt(0.0093053 + 0.0073110) = sqrt(0.0166163) = 0.128904
    assert watson_relative_acuity(10.0) == pytest.approx(0.128904, rel=1e-4)
    # 90 deg: 0.9729 / (1 + 83.0258)^2 = 0.9729 / 7060.34 = 1.37798e-4
    #         0.0271 * exp(-11.791) = 0.0271 * 7.57e-6 = 2.05e-7; sqrt(1.38003e-4) = 0.011747
    assert watson_relative_acuity(90.0) == pytest.approx(0.011747, rel=1e-3)
    # fovea: 0.9729 + 0.0271 = 1
    assert watson_relative_acuity(0.0) == pytest.approx(1.0, abs=1e-15)
    # sign of eccentricity is ignored
    assert watson_relative_acuity(-10.0) == watson_relative_acuity(10.0)


def test_noise_at_90_deg_is_about_85_times_foveal() -> None:
    ratio = acuity_noise_factor(90.0) / acuity_noise_factor(0.0)
    assert ratio == pytest.approx(85.1, rel=2e-3)  # 1 / 0.011747 = 85.13
    assert acuity_noise_factor(10.0) == pytest.approx(7.758, rel=1e-3)  # 1 / 0.128904
    # acuity falls monotonically away from the fovea
    e = np.linspace(0.0, 180.0, 50)
    assert np.all(np.diff(acuity_noise_factor(e)) > 0)


def test_eccentricity_geometry() -> None:
    # eye at origin, gaze heading 0 = +y
    ecc = eccentricity_deg(0.0, 0.0, 0.0,
                           np.array([0.0, 5.0, 0.0, -1.0, 1.0]),
                           np.array([5.0, 0.0, -5.0, 1.0, 1.0]))
    # target straight ahead 0; on +x 90; behind 180; at (-1, 1) 45; at (1, 1) 45
    np.testing.assert_allclose(ecc, [0.0, 90.0, 180.0, 45.0, 45.0], atol=1e-12)
    # gaze heading +90 deg points to +x: a vehicle at (20, 0) seen from (0, -3)
    # lies at atan(3/20) = 8.531 deg from the gaze line
    e2 = eccentricity_deg(0.0, -3.0, np.pi / 2, 20.0, 0.0)
    assert e2 == pytest.approx(np.degrees(np.arctan(3.0 / 20.0)), rel=1e-12)
    # wrap-around: gaze at +170 deg, target at bearing -170 deg -> 20 deg apart
    b = np.radians(-170.0)
    e3 = eccentricity_deg(0.0, 0.0, np.radians(170.0), np.sin(b), np.cos(b))
    assert e3 == pytest.approx(20.0, rel=1e-9)
