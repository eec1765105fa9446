"""The bounded forward NLL (issue 15): the density floored a few bandwidths past the data."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.evaluation.objective import OBJECTIVES
from fitting.measures.feature_kde import BOUNDED_FLOOR_BW, FeatureKDE
from fitting.measures.metrics import RealReference, feature_nll


def test_a_sample_far_outside_costs_exactly_the_floor() -> None:
    x = np.random.default_rng(0).normal(1.4, 0.2, 500)  # m/s, like walking speeds
    kde = FeatureKDE(x, "ped_speed")
    h = kde.bandwidth
    far = np.array([x.max() + 1e3 * h, x.min() - 1e3 * h])
    floor = kde.floor_logpdf
    assert np.isfinite(floor)
    np.testing.assert_array_equal(kde.bounded_logpdf(far), [floor, floor])
    assert np.all(kde.logpdf(far) < floor - 1e5)  # unbounded: half a million nats
    # The floor is the density BOUNDED_FLOOR_BW bandwidths out, on the lower side.
    ends = np.array([x.min() - BOUNDED_FLOOR_BW * h, x.max() + BOUNDED_FLOOR_BW * h])
    assert floor == pytest.approx(kde.logpdf_exact(ends).min(), abs=1e-3)
    # Inside the data the bounded density is the density.
    inside = np.linspace(np.percentile(x, 5), np.percentile(x, 95), 50)
    np.testing.assert_array_equal(kde.bounded_logpdf(inside), kde.logpdf(inside))


def test_the_bounded_composite_is_not_decided_by_one_far_sample() -> None:
    rng = np.random.default_rng(1)
    real = {"ped_speed": rng.normal(1.4, 0.2, 300), "veh_speed": rng.normal(3.0, 1.0, 300)}
    ref = RealReference.fit(real, ("ped_speed", "veh_speed"))
    model = {"ped_speed": np.array([[1.4, 1.5, 1.3, 1.4]]),
             "veh_speed": np.array([[3.0, 2.5, 3.5, 300.0]])}  # one sample 300 sd away
    seg = np.array([0])
    plain = feature_nll(ref, model, seg, 1)
    bounded = feature_nll(ref, model, seg, 1, bounded=True)
    assert plain["veh_speed"] > 1e4
    assert bounded["veh_speed"] < 0.25 * (-ref.kdes["veh_speed"].floor_logpdf) + 2.0
    assert bounded["ped_speed"] == pytest.approx(plain["ped_speed"])
    assert "bounded" in OBJECTIVES and OBJECTIVES[0] == "nll"
