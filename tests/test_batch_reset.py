"""pedmujoco.sim.batch_reset: a batched reset leaves the simulator exactly as one-by-one resets do."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.batch_reset import reset_many
from pedmujoco.sim.config import INITIAL_BELIEFS
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler

N = 40


def _draws(cfg: SimConfig, seeds: range, population: Population | None) -> list:
    sampler = EmbeddedStartSampler(cfg.geometry)
    return [draw_episode(np.random.default_rng(s), sampler, cfg.max_steps, population=population)
            for s in seeds]


def _assert_same(a: BatchSim, b: BatchSim) -> None:
    """Every named array of the two sims' state dicts equal to the bit (NaN == NaN)."""
    sa, sb = a.state_dict(), b.state_dict()
    for part in ("arrays", "percept", "gait", "belief"):
        assert sa[part].keys() == sb[part].keys()
        for k in sa[part]:
            np.testing.assert_array_equal(sa[part][k], sb[part][k], err_msg=f"{part}.{k}")


def _step(sim: BatchSim, rng: np.random.Generator, k: int) -> None:
    """k steps of random actions within the bounds (moves the state off the reset)."""
    b = sim.action_bounds
    for _ in range(k):
        sim.step(rng.uniform(b.ped_low, b.ped_high, (sim.n, len(b.ped_low))),
                 rng.uniform(b.veh_low, b.veh_high, (sim.n, len(b.veh_low))))


@pytest.mark.parametrize("variant", ["VMC", "NC", "VC_noise", "VC_kalman"])
@pytest.mark.parametrize("initial_belief", INITIAL_BELIEFS)
def test_batched_reset_equals_one_by_one(variant: str, initial_belief: str) -> None:
    cfg = SimConfig(initial_belief=initial_belief)
    v = get_variant(variant)
    draws = _draws(cfg, range(N), population=None)
    one, many = BatchSim(N, v, cfg), BatchSim(N, v, cfg)
    for i, d in enumerate(draws):
        one.reset_one(i, d)
    reset_many(many, np.arange(N), draws)
    _assert_same(one, many)
    # ... and they stay equal when stepped (the beliefs and the gait were set alike).
    _step(one, np.random.default_rng(7), 5)
    _step(many, np.random.default_rng(7), 5)
    _assert_same(one, many)


def test_partial_batched_reset_of_a_running_batch_equals_one_by_one() -> None:
    """Resetting some rows mid-episode (a training batch) leaves the others untouched."""
    cfg = SimConfig()
    v = get_variant("VMC")
    first = _draws(cfg, range(N), Population.midpoint())
    one, many = BatchSim(N, v, cfg), BatchSim(N, v, cfg)
    reset_many(one, np.arange(N), first)
    reset_many(many, np.arange(N), first)
    _step(one, np.random.default_rng(3), 8)
    _step(many, np.random.default_rng(3), 8)
    rows = np.array([31, 2, 17, 5])  # unsorted on purpose
    again = _draws(cfg, range(100, 104), Population.midpoint())
    for i, d in zip(rows, again, strict=True):
        one.reset_one(int(i), d)
    reset_many(many, rows, again)
    _assert_same(one, many)
    assert np.all(many.steps[rows] == 0) and np.all(many.steps[np.setdiff1d(np.arange(N), rows)] > 0)


def test_batched_reset_refuses_bad_indices() -> None:
    cfg = SimConfig()
    sim = BatchSim(3, get_variant("VMC"), cfg)
    d = _draws(cfg, range(2), None)
    with pytest.raises(ValueError, match="2 indices but 1 draws"):
        reset_many(sim, [0, 1], d[:1])
    with pytest.raises(ValueError, match="distinct"):
        reset_many(sim, [1, 1], d)
    with pytest.raises(ValueError, match=r"in \[0, 3\)"):
        reset_many(sim, [0, 3], d)



def test_feature_nll_of_sorted_groups_equals_that_of_interleaved_groups() -> None:
    """The sorted-rows fast path of feature_nll (slices) scores exactly as the mask path:
    the same rows with the groups interleaved (each group's rows in the same order)."""
    from fitting.measures.metrics import RealReference, feature_nll

    g = np.random.default_rng(0)
    m, t, n_seg = 24, 15, 6
    real = {"a": g.normal(0.0, 1.0, 200), "b": g.normal(2.0, 0.5, 200)}
    ref = RealReference.fit(real, features=("a", "b"))
    model = {"a": g.normal(0.5, 2.0, (m, t)), "b": g.normal(2.0, 3.0, m)}
    model["a"][g.random((m, t)) < 0.2] = np.nan  # undefined samples are skipped alike
    seg = np.repeat(np.arange(n_seg), m // n_seg)
    order = np.argsort(np.tile(np.arange(m // n_seg), n_seg), kind="stable")  # interleave groups
    sorted_scores = feature_nll(ref, model, seg, n_seg)
    mixed = feature_nll(ref, {k: v[order] for k, v in model.items()}, seg[order], n_seg)
    assert np.any(np.diff(seg[order]) < 0)  # the mask path is the one taken
    assert sorted_scores == mixed
