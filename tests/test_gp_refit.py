"""fitting.optimise.gp_refit: skopt's GP with the kernel hyper-parameters optimised every k-th fit,
and minimise() with that schedule (quality on a known bowl, bit-identical resume)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone
from skopt.learning import GaussianProcessRegressor
from skopt.utils import cook_estimator, normalize_dimensions

from fitting.optimise.bo import minimise
from fitting.optimise.bo_settings import BOSettings
from fitting.optimise.gp_refit import RefitSchedule, ScheduledGP

DIMS = [(-2.0, 2.0), (-1.0, 3.0), (0.0, 1.0)]


def _gp(schedule: RefitSchedule | None) -> ScheduledGP:
    base = cook_estimator("GP", space=normalize_dimensions(DIMS), random_state=0, noise="gaussian")
    return ScheduledGP(**base.get_params(deep=False), schedule=schedule)


def _data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(seed)
    x = g.random((n, len(DIMS)))
    y = np.sin(3 * x[:, 0]) + (x[:, 1] - 0.4) ** 2 + 0.05 * g.standard_normal(n)
    return x, y


def test_every_fit_refitted_is_skopts_gp() -> None:
    x, y = _data(40)
    base = cook_estimator("GP", space=normalize_dimensions(DIMS), random_state=0, noise="gaussian")
    plain = clone(base).fit(x, y)
    ours = clone(_gp(RefitSchedule(1))).fit(x, y)  # cloned as skopt does before a fit
    np.testing.assert_array_equal(plain.kernel_.theta, ours.kernel_.theta)  # same hyper-parameters
    np.testing.assert_array_equal(plain.alpha_, ours.alpha_)
    assert plain.noise_ == ours.noise_
    xt = _data(15, seed=1)[0]
    for a, b in zip(plain.predict(xt, return_std=True), ours.predict(xt, return_std=True), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-10)  # the sd to rounding (predict)


def test_fits_between_refits_keep_the_last_fitted_hyperparameters() -> None:
    """Fits 1..k-1 condition on the new points with fit 0's kernel, learned noise included;
    fit k optimises again (and finds other hyper-parameters on other data)."""
    schedule = RefitSchedule(3)
    proto = _gp(schedule)
    x, y = _data(60)
    first = clone(proto).fit(x[:30], y[:30])
    theta0 = first.kernel_.theta
    second = clone(proto).fit(x[:45], y[:45])  # same hyper-parameters, more points
    assert schedule.fits == 2 and schedule.optimised == 1
    np.testing.assert_array_equal(second.kernel_.theta, theta0)
    assert second.noise_ == pytest.approx(first.noise_, rel=1e-12)
    # ... and it is the GP with those hyper-parameters fixed, conditioned on all 45 points.
    fixed = GaussianProcessRegressor(kernel=schedule.kernel, optimizer=None, normalize_y=True,
                                     noise="gaussian").fit(x[:45], y[:45])
    xt = _data(10, seed=2)[0]
    np.testing.assert_allclose(second.predict(xt), fixed.predict(xt), rtol=1e-12, atol=1e-12)
    clone(proto).fit(x[:50], y[:50])
    third = clone(proto).fit(x, y)  # fit 3: optimised again
    assert schedule.optimised == 2
    assert not np.array_equal(third.kernel_.theta, theta0)


def test_fast_predictive_sd_equals_skopts() -> None:
    """The matrix-product posterior sd is skopt's einsum one to rounding, at the same mean."""
    x, y = _data(80)
    ours = clone(_gp(RefitSchedule(5))).fit(x, y)
    xt = _data(300, seed=3)[0]
    mean, sd = ours.predict(xt, return_std=True)
    ref_mean, ref_sd = GaussianProcessRegressor.predict(ours, xt, return_std=True)
    np.testing.assert_array_equal(mean, ref_mean)
    np.testing.assert_allclose(sd, ref_sd, rtol=1e-7, atol=1e-10)
    assert np.all(sd > 0) and sd.std() > 0  # a real posterior sd, not a constant


def test_schedule_refuses_zero() -> None:
    with pytest.raises(ValueError, match="gp_refit_every"):
        RefitSchedule(0)
    with pytest.raises(ValueError, match="gp_refit_every"):
        BOSettings(gp_refit_every=0)


def _bowl(calls: list) -> object:
    def f(p: dict[str, float]) -> float:
        calls.append(p)
        return (p["a"] - 0.7) ** 2 + (p["b"] - 1.9) ** 2
    return f


BOX = {"a": (-2.0, 2.0), "b": (-1.0, 3.0)}
LAZY = BOSettings(n_calls=24, n_initial=8, seed=3, n_points=500, gp_refit_every=4)


def test_scheduled_fit_finds_the_bowl_and_resumes_bit_identically(tmp_path: Path) -> None:
    full = minimise(_bowl([]), BOX, LAZY, progress=False)
    best_random = min(e.nll for e in full.evaluations[: LAZY.n_initial])
    assert full.nll < best_random / 5
    assert abs(full.best["a"] - 0.7) < 0.2 and abs(full.best["b"] - 1.9) < 0.2
    every = minimise(_bowl([]), BOX, BOSettings(n_calls=24, n_initial=8, seed=3, n_points=500),
                     progress=False)
    assert full.to_json() != every.to_json()  # the schedule is in effect
    ck = tmp_path / "checkpoint.json"
    calls: list = []
    f = _bowl(calls)
    k = 14  # killed between two hyper-parameter fits

    def dies(p: dict[str, float]) -> float:
        if len(calls) == k:
            raise KeyboardInterrupt("killed")
        return f(p)  # type: ignore[operator]

    with pytest.raises(KeyboardInterrupt):
        minimise(dies, BOX, LAZY, checkpoint=ck, progress=False)
    assert len(json.loads(ck.read_text())["evaluations"]) == k
    again: list = []
    resumed = minimise(_bowl(again), BOX, LAZY, checkpoint=ck, resume=True, progress=False)
    assert len(again) == LAZY.n_calls - k
    assert resumed.to_json() == full.to_json()

