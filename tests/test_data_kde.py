"""Start-state KDE: marginals match the data, samples stay physical, CrossingEnv takes it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import ks_2samp

from data.derived.kde import DEFAULT_FEATURES, PhysicalBounds, StartStateKDE
from pedmujoco.envs.env import CrossingEnv
from pedmujoco.world.start_states import StartState


def data_states(n: int = 150, seed: int = 1) -> list[StartState]:
    """Start states like the paper's: vehicle 10-25 m upstream, pedestrian near the
    kerb, slow pedestrians close to the 0 m/s bound so rejection matters."""
    rng = np.random.default_rng(seed)
    return [
        StartState(
            ped_x=float(rng.normal(0.0, 3.0)),
            ped_y=float(-2.0 - rng.gamma(2.0, 0.8)),
            ped_speed=float(rng.gamma(3.0, 0.25)),
            ped_heading=0.0,
            veh_x=float(rng.uniform(10.0, 25.0)),
            veh_speed=float(rng.normal(7.0, 1.5)),
        )
        for _ in range(n)
    ]


def test_marginals_match_and_bounds_hold() -> None:
    states = data_states()
    kde = StartStateKDE(states)
    samples = kde.sample_n(np.random.default_rng(0), 2000)
    b = PhysicalBounds()
    assert all(b.valid(s) for s in samples)
    for f in DEFAULT_FEATURES:
        d = np.array([getattr(s, f) for s in states])
        x = np.array([getattr(s, f) for s in samples])
        assert ks_2samp(d, x).statistic < 0.15, f
    assert min(s.ped_speed for s in samples) >= 0.0
    assert min(s.veh_x for s in samples) > 0.0
    # joint structure kept: the KDE is not a product of marginals fitted separately
    assert kde.kde.covariance.shape == (5, 5)


def test_uses_scott_bandwidth() -> None:
    states = data_states(n=100)
    kde = StartStateKDE(states)
    assert kde.kde.factor == pytest.approx(100 ** (-1.0 / (5 + 4)))


def test_sampling_is_seeded_and_heading_points_at_the_crossing() -> None:
    kde = StartStateKDE(data_states())
    a = kde.sample(np.random.default_rng(5))
    b = kde.sample(np.random.default_rng(5))
    assert a == b
    # not modelled: heading towards the crossing point, acceleration 0
    assert np.sign(a.ped_heading) == -np.sign(a.ped_x) or a.ped_x == 0
    assert a.veh_accel == 0.0


def test_impossible_bounds_fail_loudly() -> None:
    kde = StartStateKDE(data_states(), bounds=PhysicalBounds(veh_x=(100.0, 200.0)), max_tries=50)
    with pytest.raises(RuntimeError, match="valid states"):
        kde.sample(np.random.default_rng(0))


def test_from_set_and_crossing_env_accepts_it() -> None:
    from test_data_canonical import synthetic_pair

    from data.canonical.load import make_set

    rng = np.random.default_rng(2)
    s = make_set(
        [synthetic_pair(f"p{i}", veh_x0=rng.uniform(12, 24), veh_v0=rng.uniform(5, 9),
                        ped_x0=rng.uniform(-3, 3), ped_y0=rng.uniform(-5, -2),
                        ped_v=rng.uniform(0.9, 1.6)) for i in range(12)],
        "synthetic", 0.1,
    )
    kde = StartStateKDE.from_set(s)
    np.testing.assert_allclose(kde.data[:, DEFAULT_FEATURES.index("veh_x")],
                               [p.veh_x[0] for p in s])
    env = CrossingEnv(start_sampler=kde)
    env.reset(seed=3)
    assert env.draws is not None
    st = env.draws.start
    assert isinstance(st, StartState) and PhysicalBounds().valid(st)
    env.reset(seed=3)
    assert env.draws.start == st
