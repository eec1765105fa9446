"""Tests of the Kalman perception: filterpy reference vs the batched numpy copy."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.humans.perception import (
    BatchKalman,
    KalmanBelief,
    cv_process_noise,
)
from pedmujoco.humans.vision import acuity_noise_factor, position_noise_sd

DT = 0.1  # s


def test_process_noise_is_white_noise_acceleration() -> None:
    # Q for [x, v] with accel sd 2 m/s^2, dt 0.1 s: var 4 times
    # [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] = 4 * [[2.5e-5, 5e-4], [5e-4, 1e-2]]
    np.testing.assert_allclose(cv_process_noise(1, DT, 2.0),
                               [[1e-4, 2e-3], [2e-3, 4e-2]], rtol=1e-12)
    # 2-D: the same blocks per axis, order [x, y, vx, vy], no cross-axis terms
    q2 = cv_process_noise(2, DT, 2.0)
    assert q2[0, 2] == pytest.approx(2e-3) and q2[0, 1] == 0.0 and q2[0, 3] == 0.0


@pytest.mark.parametrize("dim_pos", [1, 2])
def test_batch_matches_filterpy(dim_pos: int) -> None:
    rng = np.random.default_rng(0)
    n_envs, n = 6, 2 * dim_pos
    accel_sd = 1.5
    mean = rng.normal(size=(n_envs, n)) * 5.0
    # A random positive-definite [pos, vel] block per axis; axes uncoupled, as the
    # CV model (F, H, Q, isotropic R) never couples them.
    cov = np.zeros((n_envs, n, n))
    for ax in range(dim_pos):
        a = rng.normal(size=(n_envs, 2, 2))
        blk = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(2)
        sel = np.ix_([ax, ax + dim_pos], [ax, ax + dim_pos])
        cov[:, sel[0], sel[1]] = blk
    batch = BatchKalman(n_envs, dim_pos, DT, accel_sd)
    batch.reset(np.arange(n_envs), mean, cov)
    refs = [KalmanBelief(dim_pos, DT, accel_sd, mean[i], cov[i]) for i in range(n_envs)]
    for _ in range(150):
        z = rng.normal(size=(n_envs, dim_pos)) * 3.0
        sd = rng.uniform(0.05, 5.0, size=n_envs)  # varying observation noise
        batch.predict()
        batch.update(z, sd)
        for i, ref in enumerate(refs):
            ref.predict()
            ref.update(z[i], sd[i])
    for i, ref in enumerate(refs):
        np.testing.assert_allclose(batch.x[i], ref.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(batch.P[i], ref.P, rtol=1e-9, atol=1e-15)


def test_constant_speed_target_converges_and_variance_shrinks() -> None:
    rng = np.random.default_rng(1)
    n_envs = 4
    x_true = np.full(n_envs, 30.0)  # m, vehicle position
    v_true = -10.0  # m/s, approaching along -x
    obs_sd = np.full(n_envs, 1.0)  # m
    mean = np.column_stack([x_true + 3.0 * rng.standard_normal(n_envs),
                            v_true + 3.0 * rng.standard_normal(n_envs)])
    bk = BatchKalman(n_envs, 1, DT, accel_sd=0.2)
    bk.reset(np.arange(n_envs), mean, np.diag([9.0, 9.0]))
    var0_pos, var0_vel = bk.pos_var.copy(), bk.vel_var.copy()
    for _ in range(100):  # 10 s
        x_true = x_true + v_true * DT
        bk.predict()
        bk.update(x_true + obs_sd * rng.standard_normal(n_envs), obs_sd)
    assert np.all(bk.pos_var < var0_pos / 10)
    assert np.all(bk.vel_var < var0_vel / 10)
    # estimates within 4 posterior sd of the truth (and within 0.5 m/s)
    assert np.all(np.abs(bk.vel - v_true) < 4 * np.sqrt(bk.vel_var))
    assert np.all(np.abs(bk.vel - v_true) < 0.5)
    assert np.all(np.abs(bk.pos - x_true) < 4 * np.sqrt(bk.pos_var))


def test_looking_at_the_vehicle_lowers_uncertainty_about_it() -> None:
    # Two pedestrians, same vehicle 25 m away (d_l = 25 m along x), nu = 0.005 rad;
    # env 0 looks at it (ecc 0), env 1 looks 90 deg away.
    base_sd = position_noise_sd(25.0, 25.0, 1.6, 0.005)
    sd = base_sd * acuity_noise_factor(np.array([0.0, 90.0]))
    bk = BatchKalman(2, 1, DT, accel_sd=2.0)
    bk.reset(np.arange(2), [25.0, -10.0], np.diag([base_sd**2, 4.0]))
    rng = np.random.default_rng(2)
    for _ in range(20):
        bk.predict()
        bk.update(25.0 + sd * rng.standard_normal(2), sd)
    assert bk.pos_var[0] < bk.pos_var[1] / 10
    assert bk.vel_var[0] < bk.vel_var[1]


def test_reset_rejects_cross_axis_covariance() -> None:
    bk = BatchKalman(1, 2, DT, 1.0)
    cov = np.eye(4)
    cov[0, 1] = cov[1, 0] = 0.3  # x-y coupling
    with pytest.raises(ValueError, match="couples different axes"):
        bk.reset([0], np.zeros(4), cov)


@pytest.mark.parametrize("dim_pos", [1, 2])
def test_fused_predict_update_equals_predict_then_update(dim_pos: int) -> None:
    rng = np.random.default_rng(3)
    n_envs, n = 4, 2 * dim_pos
    a, b = BatchKalman(n_envs, dim_pos, DT, 1.2), BatchKalman(n_envs, dim_pos, DT, 1.2)
    mean = rng.normal(size=(n_envs, n))
    cov = np.broadcast_to(np.diag(rng.uniform(0.5, 2.0, n)), (n_envs, n, n))
    a.reset(np.arange(n_envs), mean, cov)
    b.reset(np.arange(n_envs), mean, cov)
    for _ in range(50):
        z = rng.normal(size=(n_envs, dim_pos))
        sd = rng.uniform(0.1, 3.0, n_envs)
        a.predict()
        a.update(z, sd)
        b.predict_update(z, sd)
    np.testing.assert_allclose(b.x, a.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-12, atol=1e-14)


def test_three_axis_bank_equals_one_filterpy_filter_per_target() -> None:
    # The simulator's layout: axis 0 the vehicle's x (accel sd 2 m/s^2, the pedestrian's
    # belief), axes 1-2 the pedestrian's x, y (accel sd 1 m/s^2, the driver's belief),
    # each with its own observation sd.
    rng = np.random.default_rng(4)
    n_envs = 3
    bank = BatchKalman(n_envs, 3, DT, accel_sd=[2.0, 1.0, 1.0])
    mean = np.column_stack([rng.normal(20, 3, n_envs), rng.normal(0, 1, (n_envs, 2)),
                            rng.normal(-8, 1, n_envs), rng.normal(0, 0.3, (n_envs, 2))])
    var = rng.uniform(0.5, 4.0, (n_envs, 6))
    bank.reset(np.arange(n_envs), mean, var[:, :, None] * np.eye(6))
    veh = [KalmanBelief(1, DT, 2.0, mean[i, [0, 3]], np.diag(var[i, [0, 3]])) for i in range(n_envs)]
    ped = [KalmanBelief(2, DT, 1.0, mean[i, [1, 2, 4, 5]], np.diag(var[i, [1, 2, 4, 5]]))
           for i in range(n_envs)]
    for _ in range(100):
        z = rng.normal(size=(n_envs, 3)) * 2.0
        sd_veh, sd_ped = rng.uniform(0.05, 5.0, n_envs), rng.uniform(0.01, 1.0, n_envs)
        bank.predict_update(z, np.column_stack([sd_veh, sd_ped, sd_ped]))
        for i in range(n_envs):
            veh[i].predict()
            veh[i].update(z[i, :1], sd_veh[i])
            ped[i].predict()
            ped[i].update(z[i, 1:], sd_ped[i])
    for i in range(n_envs):
        np.testing.assert_allclose(bank.x[i, [0, 3]], veh[i].x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(bank.x[i, [1, 2, 4, 5]], ped[i].x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(bank.P[i][np.ix_([0, 3], [0, 3])], veh[i].P, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(bank.P[i][np.ix_([1, 2, 4, 5], [1, 2, 4, 5])], ped[i].P,
                                   rtol=1e-9, atol=1e-15)
    # The vehicle axis forgets faster (larger process noise) at the same observation sd.
    assert bank.Q[0, 0] == pytest.approx(4 * bank.Q[1, 1])


def test_bank_rejects_bad_accel_sd() -> None:
    with pytest.raises(ValueError, match="accel_sd"):
        BatchKalman(2, 3, DT, accel_sd=[1.0, 2.0])
    with pytest.raises(ValueError, match="accel_sd"):
        BatchKalman(2, 1, DT, accel_sd=-1.0)
