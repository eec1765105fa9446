"""Behavioural features against hand computations on straight-line trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.measures.features import PET_CLIP_S, States, compute_features, projected_pet, time_derivative

DT = 0.1  # s


def _states(n: int = 41, ped_y0: float = -3.0, ped_v: float = 1.5, veh_x0: float = 20.0,
            veh_v: float = 5.0, veh_a: float = 0.0, turn_rate: float = 0.0) -> States:
    """One row: pedestrian from (1, ped_y0) at ped_v m/s, heading turning at turn_rate rad/s
    from 0; vehicle on the lane centre from veh_x0 at veh_v m/s, accelerating at veh_a."""
    t = np.arange(n) * DT
    heading = turn_rate * t
    v = veh_v + veh_a * t
    row = dict(
        ped_x=1.0 + ped_v * t * np.sin(heading), ped_y=ped_y0 + ped_v * t, ped_speed=np.full(n, ped_v),
        ped_heading=heading, veh_x=veh_x0 - veh_v * t - 0.5 * veh_a * t**2, veh_y=np.zeros(n), veh_speed=v)
    return States(DT, np.array([n]), **{k: a[None] for k, a in row.items()})


def test_pet_positive_when_the_pedestrian_crosses_first() -> None:
    # Pedestrian 3 m before y = 0 at 1.5 m/s: passes after 2 s. Vehicle 20 m before x = 0
    # at 5 m/s: after 4 s. PET = 4 - 2 = +2 s.
    assert projected_pet(-3.0, 1.5, 0.0, 20.0, 5.0) == pytest.approx(2.0)
    # Vehicle 5 m away: passes after 1 s, before the pedestrian: PET = 1 - 2 = -1 s.
    assert projected_pet(-3.0, 1.5, 0.0, 5.0, 5.0) == pytest.approx(-1.0)
    # A pedestrian walking at 60 deg from +y has v_y = 0.75 m/s: 4 s to go, PET = 0.
    assert projected_pet(-3.0, 1.5, np.pi / 3, 20.0, 5.0) == pytest.approx(0.0, abs=1e-9)


def test_pet_is_constant_along_constant_velocity_trajectories() -> None:
    # Projected on straight lines, every sample predicts the same passing times, also
    # after the pedestrian has passed (negative times to go): PET stays +2 s.
    pet = compute_features(_states())["pet"][0]
    np.testing.assert_allclose(pet, 2.0, atol=1e-9)


def test_pet_of_standing_agents_is_clipped_not_infinite() -> None:
    # A standing pedestrian before the lane never passes: the vehicle is first (clip).
    assert projected_pet(-3.0, 0.0, 0.0, 20.0, 5.0) == -PET_CLIP_S
    # A stopped vehicle upstream never passes: the pedestrian is first.
    assert projected_pet(-3.0, 1.5, 0.0, 20.0, 0.0) == PET_CLIP_S


def test_speed_acceleration_and_distance() -> None:
    f = compute_features(_states(veh_v=8.0, veh_a=-2.0))
    np.testing.assert_allclose(f["veh_accel"][0], -2.0, atol=1e-9)  # constant braking
    np.testing.assert_allclose(f["ped_accel"][0], 0.0, atol=1e-12)
    # t = 0: pedestrian (1, -3), vehicle (20, 0): distance sqrt(19^2 + 3^2)
    assert f["distance"][0, 0] == pytest.approx(np.hypot(19.0, 3.0))


def test_angular_velocity_of_a_constant_turn() -> None:
    f = compute_features(_states(turn_rate=0.3))
    np.testing.assert_allclose(f["ped_angular_velocity"][0], 0.3, atol=1e-9)  # rad/s
    np.testing.assert_allclose(f["ped_angular_accel"][0], 0.0, atol=1e-9)


def test_heading_wrap_does_not_make_a_spike() -> None:
    # Walking heading crossing +-pi (turning through "backwards"): unwrapped before
    # differencing, so the angular velocity stays at the turn rate.
    s = _states(turn_rate=0.5)
    h = (s.ped_heading + 3.0 + np.pi) % (2 * np.pi) - np.pi
    f = compute_features(s._replace(ped_heading=h))
    np.testing.assert_allclose(f["ped_angular_velocity"][0], 0.5, atol=1e-9)


def test_time_derivative_of_ragged_rows_matches_numpy_gradient() -> None:
    g = np.random.default_rng(0)
    a = g.normal(size=(3, 9))
    length = np.array([9, 5, 2])
    a[1, 5:] = np.nan
    a[2, 2:] = np.nan
    d = time_derivative(a, length, DT)
    for r, n in enumerate(length):
        np.testing.assert_allclose(d[r, :n], np.gradient(a[r, :n], DT))
        assert np.all(np.isnan(d[r, n:]))
