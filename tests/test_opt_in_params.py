"""Opt-in non-policy parameters (issue 15): per-agent time-cost coefficients and the
driver's comfort cost, drawn per episode, observed, in the reward, fitted like nu and w."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.optimise.setup import default_bounds
from pedmujoco import CrossingEnv
from pedmujoco.humans.params import EXTRA_DEFAULTS, PARAM_NAMES, Population
from pedmujoco.sim.batch import draw_episode
from pedmujoco.task.observations import pedestrian_features, vehicle_features
from pedmujoco.task.rewards import RewardConfig, comfort_cost, pedestrian_terms, vehicle_terms
from pedmujoco.task.variants import PAPER_VARIANTS, VARIANTS
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

PED, VEH = "pedestrian", "vehicle"
EXTRA = ("c_time_ped", "c_time_veh", "c_comfort_veh")


def population(**mu: float) -> Population:
    base = Population.midpoint()
    return Population(mu={**base.mu, **mu}, sigma={p: 0.0 for p in (*PARAM_NAMES, *EXTRA)})


def test_the_papers_variants_are_unchanged() -> None:
    for name in PAPER_VARIANTS:
        v = VARIANTS[name]
        assert not (v.time_cost or v.veh_comfort)
        names = [f.name for f in pedestrian_features(v) + vehicle_features(v)]
        assert not any("c_time" in n or "comfort" in n for n in names)
    # Their draws are the ones they had: the opt-in parameters are drawn after everything else.
    d = draw_episode(np.random.default_rng(7), EmbeddedStartSampler(), 200)
    rng = np.random.default_rng(7)
    pop = Population.sample(rng)
    indiv = pop.draw_individual(rng)
    start = EmbeddedStartSampler().sample(rng)
    assert {p: d.population.mu[p] for p in PARAM_NAMES} == {p: pop.mu[p] for p in PARAM_NAMES}
    assert {p: d.individual[p] for p in PARAM_NAMES} == indiv and d.start == start
    np.testing.assert_array_equal(d.belief_z, rng.standard_normal(6))
    # A population given without them holds the paper's fixed values.
    four = Population(mu={p: 0.1 for p in PARAM_NAMES}, sigma={p: 0.0 for p in PARAM_NAMES})
    assert {p: four.mu[p] for p in EXTRA} == EXTRA_DEFAULTS
    assert all(four.sigma[p] == 0.0 for p in EXTRA)


def test_the_parameters_reach_the_observation() -> None:
    env = CrossingEnv("VMC_time_comfort", population=population(c_time_ped=0.8, c_time_veh=0.3,
                                                                 c_comfort_veh=0.2))
    obs, _ = env.reset(seed=0)
    for agent, name, value in ((PED, "c_time_ped", 0.8), (VEH, "c_time_veh", 0.3),
                               (VEH, "c_comfort_veh", 0.2), (PED, "mu_c_time_veh", 0.3),
                               (PED, "mu_c_comfort_veh", 0.2), (VEH, "mu_c_time_ped", 0.8)):
        norm = env.sim.ped_norm if agent == PED else env.sim.veh_norm
        i = norm.index(name)
        assert norm.denormalise(obs[agent])[i] == pytest.approx(value, abs=1e-6), name


def test_a_larger_time_cost_lowers_the_arrival_reward_by_the_coefficient_times_t() -> None:
    arrivals = {}
    for c in (0.2, 0.9):
        env = CrossingEnv("VMC_time", population=population(c_time_ped=c))
        # Vehicle far away and stopped: the pedestrian walks straight across undisturbed.
        env.reset(seed=1, options={"start_state": StartState(0.0, -3.0, 1.3, 0.0, 40.0, 0.0)})
        for _ in range(200):
            _, rew, _, _, info = env.step({PED: np.array([1.5, 0.0, 0.0]), VEH: np.array([0.0])})
            if info[PED]["reward_terms"]["arrive"] != 0.0:
                arrivals[c] = (info[PED]["reward_terms"]["arrive"], float(env.sim.t[0]))
                break
    (r_lo, t_lo), (r_hi, t_hi) = arrivals[0.2], arrivals[0.9]
    assert t_lo == t_hi > 0  # the same walk (the coefficient is drawn last, sigma 0)
    assert r_lo - r_hi == pytest.approx((0.9 - 0.2) * t_lo, rel=1e-12)
    assert r_lo == pytest.approx(RewardConfig().arrive_base - 0.2 * t_lo, rel=1e-12)
    # The pure function: the paper's 0.5 without a per-episode coefficient.
    t, one = np.array([4.0]), np.array([1.0])
    z = np.zeros(1)
    assert pedestrian_terms(RewardConfig(), t, one, z, z, z, z)["arrive"][0] == 40.0 - 0.5 * 4.0
    assert vehicle_terms(RewardConfig(), t, one, z, z, np.array([0.25]))["arrive"][0] == 40.0 - 1.0


def test_the_comfort_cost_is_zero_at_constant_speed_and_grows_with_acceleration() -> None:
    live = np.ones(4, dtype=bool)
    c = comfort_cost(np.array([0.0, 1.0, -2.0, 3.0]), np.full(4, 0.2), 0.1, live)
    np.testing.assert_allclose(c, 0.2 * 0.1 * np.array([0.0, 1.0, 4.0, 9.0]))
    assert comfort_cost(np.array([2.0]), np.array([0.2]), 0.1, np.array([False]))[0] == 0.0
    costs = {}
    for a in (0.0, -1.0, -3.0):
        env = CrossingEnv("VMC_comfort", population=population(c_comfort_veh=0.2))
        env.reset(seed=2, options={"start_state": StartState(0.0, -8.0, 0.0, 0.0, 40.0, 10.0)})
        terms = []
        for _ in range(10):
            _, _, _, _, info = env.step({PED: np.array([0.0, 0.0, 0.0]), VEH: np.array([a])})
            terms.append(info[VEH]["reward_terms"]["comfort"])
            assert terms[-1] == pytest.approx(-0.2 * float(env.sim.veh.accel[0]) ** 2 * 0.1)
        costs[a] = -sum(terms)
    assert costs[0.0] == 0.0 < costs[-1.0] < costs[-3.0]
    # The paper's driver pays none.
    env = CrossingEnv("VMC")
    env.reset(seed=2, options={"start_state": StartState(0.0, -8.0, 0.0, 0.0, 40.0, 10.0)})
    _, _, _, _, info = env.step({PED: np.array([0.0, 0.0, 0.0]), VEH: np.array([-3.0])})
    assert info[VEH]["reward_terms"]["comfort"] == 0.0


def test_fitting_searches_the_new_parameters_in_their_ranges() -> None:
    b = default_bounds("VMC_time_comfort")
    for p in EXTRA:
        assert f"mu_{p}" in b and f"sigma_{p}" in b
    assert b["mu_c_time_ped"][0] < EXTRA_DEFAULTS["c_time_ped"] < b["mu_c_time_ped"][1]
    assert "mu_c_time_ped" not in default_bounds("VMC")
    flat = Population.from_flat({"mu_c_comfort_veh": 0.3}).to_flat()
    assert flat["mu_c_comfort_veh"] == 0.3 and flat["mu_c_time_veh"] == Population.midpoint().mu["c_time_veh"]
