"""Realism metrics with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.measures.feature_kde import FeatureKDE
from fitting.measures.features import FEATURES, States, compute_features
from fitting.measures.metrics import (
    RealReference,
    composite,
    displacement_errors,
    feature_nll,
    ks_statistics,
    reverse_nll,
)
from fitting.measures.outcomes import classify_outcomes, outcome_shares

DT = 0.1  # s


def _rows(n_rows: int = 4, n: int = 31, seed: int = 0) -> States:
    """Straight-line crossings with varied speeds and start positions."""
    g = np.random.default_rng(seed)
    t = np.arange(n) * DT
    ped_v = g.uniform(0.9, 1.6, (n_rows, 1))
    veh_v = g.uniform(4.0, 9.0, (n_rows, 1))
    ped_y0 = g.uniform(-5.0, -3.0, (n_rows, 1))
    veh_x0 = g.uniform(15.0, 30.0, (n_rows, 1))
    heading = g.normal(0.0, 0.1, (n_rows, n))
    return States(DT, np.full(n_rows, n), ped_x=g.uniform(-1, 1, (n_rows, 1)) + 0 * t,
                  ped_y=ped_y0 + ped_v * t, ped_speed=ped_v + 0.05 * g.normal(size=(n_rows, n)),
                  ped_heading=heading, veh_x=veh_x0 - veh_v * t, veh_y=np.zeros((n_rows, n)),
                  veh_speed=veh_v + 0 * t)


def test_ade_fde_zero_on_identical_trajectories() -> None:
    s = _rows()
    d = displacement_errors(s, s, np.arange(4))
    assert d.ade == d.fde == d.ade_ped == d.fde_veh == 0.0


def test_ade_fde_equal_the_offset_of_a_shifted_copy() -> None:
    s = _rows()
    shifted = s._replace(ped_x=s.ped_x + 0.3, ped_y=s.ped_y + 0.4, veh_x=s.veh_x - 2.0)
    d = displacement_errors(shifted, s, np.arange(4))
    assert d.ade_ped == pytest.approx(0.5) and d.fde_ped == pytest.approx(0.5)  # 3-4-5 triangle
    assert d.ade_veh == pytest.approx(2.0) and d.fde_veh == pytest.approx(2.0)
    assert d.ade == pytest.approx(1.25) and d.fde == pytest.approx(1.25)


def test_fde_is_the_final_error_and_ade_the_mean() -> None:
    # The pedestrian drifts 0.1 m per step along x: errors 0.1, 0.2, ..., 3.0 m over
    # samples 1..30 -> ADE = 1.55 m, FDE = 3.0 m.
    s = _rows()
    drift = s._replace(ped_x=s.ped_x + 0.1 * np.arange(31)[None])
    d = displacement_errors(drift, s, np.arange(4))
    assert d.ade_ped == pytest.approx(1.55) and d.fde_ped == pytest.approx(3.0)


def test_real_data_scores_better_under_its_own_kde_than_a_shifted_copy() -> None:
    real = compute_features(_rows(8))
    ref = RealReference.fit(real)
    seg = np.arange(8)
    own = feature_nll(ref, real, seg, 8)
    shifted = {f: v + 3.0 * np.nanstd(v) + 1.0 for f, v in real.items()}
    worse = feature_nll(ref, shifted, seg, 8)
    for f in FEATURES:
        assert own[f] < worse[f], f
    assert composite(own) < composite(worse)


def test_ks_zero_on_identical_and_one_on_disjoint_samples() -> None:
    real = compute_features(_rows(6))
    ref = RealReference.fit(real)
    ks = ks_statistics(ref, real)
    assert all(v == 0.0 for v in ks.values())
    far = {f: v + 10 * (np.nanmax(v) - np.nanmin(v)) + 1.0 for f, v in real.items()}
    assert all(v == 1.0 for v in ks_statistics(ref, far).values())


def test_kde_grid_cache_matches_the_exact_kde() -> None:
    x = np.random.default_rng(3).normal(2.0, 0.5, 300)
    k = FeatureKDE(x)
    q = np.linspace(-1.0, 5.0, 997)
    np.testing.assert_allclose(k.logpdf(q), k.logpdf_exact(q), atol=1e-4)
    far = np.array([-50.0, -3.0, 7.5, 60.0])  # outside the grid: exact log density, finite
    np.testing.assert_allclose(k.logpdf(far), k.logpdf_exact(far), rtol=1e-12)
    assert np.all(np.isfinite(k.logpdf(far)))


def test_the_tails_keep_double_precision_with_a_crowded_extreme() -> None:
    """Many data near both extremes (a crawl at a speed cap, as DUT's vehicles): beyond the
    grid the tail sums only the kernels that count, and agrees with the full KDE to 1e-13
    relative from just past the grid to hundreds of bandwidths out (there scipy's own
    logpdf still resolves it)."""
    g = np.random.default_rng(4)
    x = np.concatenate([g.uniform(0.0, 2.0, 4000), np.full(300, 2.0) - g.exponential(0.01, 300),
                        g.exponential(0.01, 300)])
    k = FeatureKDE(x)
    h = k.bandwidth
    for side, edge in ((1.0, x.max()), (-1.0, x.min())):
        q = edge + side * h * np.concatenate([np.linspace(8.01, 30.0, 300), g.uniform(30.0, 300.0, 300)])
        np.testing.assert_allclose(k.logpdf(q), k.logpdf_exact(q), rtol=1e-13)


def test_constant_real_feature_still_scores() -> None:
    k = FeatureKDE(np.zeros(50))
    assert k.logpdf(np.array([0.0]))[0] > k.logpdf(np.array([0.01]))[0]


def test_reverse_view_prefers_a_model_that_covers_the_real_values() -> None:
    real_states = _rows(5)
    real = compute_features(real_states)
    ref = RealReference.fit(real)
    seg = np.repeat(np.arange(5), 3)
    replayed = {f: v[seg] for f, v in real.items()}
    shifted = {f: v + 0.3 * (np.nanmax(v) - np.nanmin(v)) + 0.5 for f, v in replayed.items()}
    good = reverse_nll(ref, replayed, real, seg, 5)
    bad = reverse_nll(ref, shifted, real, seg, 5)
    for f in FEATURES:
        assert good[f] < bad[f], f
        assert good[f] >= 0.0  # bin masses <= 1


def _outcome_row(ped_v: float, veh_x0: float, veh_v: np.ndarray) -> States:
    n = len(veh_v)
    t = np.arange(n) * DT
    x = veh_x0 - np.concatenate([[0.0], np.cumsum(0.5 * (veh_v[1:] + veh_v[:-1]) * DT)])
    return States(DT, np.array([n]), ped_x=np.zeros((1, n)), ped_y=(-3.0 + ped_v * t)[None],
                  ped_speed=np.full((1, n), ped_v), ped_heading=np.zeros((1, n)), veh_x=x[None],
                  veh_y=np.zeros((1, n)), veh_speed=veh_v[None])


def test_outcome_classification_rule() -> None:
    n = 61
    t = np.arange(n) * DT
    # Vehicle 8 m away at 8 m/s passes x = 0 after 1 s; the pedestrian needs 2 s.
    veh_first = _outcome_row(1.5, 8.0, np.full(n, 8.0))
    # Vehicle 20 m away brakes from 6 m/s at 2 m/s^2 (stops at 3 s): pedestrian crosses at 2 s.
    yields = _outcome_row(1.5, 20.0, np.maximum(6.0 - 2.0 * t, 0.0))
    # Vehicle 30 m away keeps 6 m/s (passes at 5 s): the pedestrian crosses first at 2 s.
    no_yield = _outcome_row(1.5, 30.0, np.full(n, 6.0))
    classes = [classify_outcomes(s)[0] for s in (veh_first, yields, no_yield)]
    assert classes == ["vehicle_first", "ped_first_yield", "ped_first_no_yield"]
    shares = outcome_shares(classes + ["vehicle_first"], classes, np.array([0, 1, 2, 1]))
    assert shares["vehicle_first"] == 0.5 and shares["ped_first_yield"] == 0.25
    assert shares["agreement"] == 0.75
