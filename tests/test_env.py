"""CrossingEnv in physical terms: collisions, constraints, rewards, seeding, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from pedmujoco import CrossingEnv, Population, StartState, get_variant
from pedmujoco.envs.policy import RandomPolicy
from pedmujoco.humans.params import PARAM_NAMES
from pedmujoco.humans.vision import position_noise_sd
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import VARIANTS
from pedmujoco.world.geometry import AgentDims
from pedmujoco.world.start_states import EmbeddedStartSampler

PED, VEH = "pedestrian", "vehicle"


def fixed_population(**mu: float) -> Population:
    """A population with sigma = 0, so every individual equals mu."""
    base = Population.midpoint()
    m = dict(base.mu, **mu)
    return Population(mu=m, sigma={p: 0.0 for p in PARAM_NAMES})


def ped_action(env: CrossingEnv, speed: float, turn: float = 0.0, gaze: float = 0.0) -> np.ndarray:
    a = [speed, turn] + ([gaze] if env.variant.acuity else [])
    return np.array(a)


def run(env: CrossingEnv, ped, veh, n: int):
    """Step with fixed actions until the episode ends or n steps; return the last outputs."""
    out = None
    for _ in range(n):
        acts = {a: (ped if a == PED else veh) for a in env.agents}
        out = env.step(acts)
        if not env.agents:
            break
    return out


# --- API -------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["NC", "MC", "VC", "VMC"])
def test_pettingzoo_parallel_api(variant: str) -> None:
    parallel_api_test(CrossingEnv(variant), num_cycles=300)


def _observations_through_the_tables(sim: BatchSim) -> tuple[np.ndarray, np.ndarray]:
    raw = sim.raw_features()
    return sim.ped_norm(raw), sim.veh_norm(raw)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_observe_is_the_feature_tables_applied_to_the_raw_features(variant: str) -> None:
    """observe()'s precomputed plan equals the documented (feature, low, high) tables."""
    n_envs = 8
    sim = BatchSim(n_envs, get_variant(variant))
    rngs = [np.random.default_rng(50 + i) for i in range(n_envs)]
    draws = [draw_episode(rngs[i], EmbeddedStartSampler(), sim.cfg.max_steps) for i in range(n_envs)]
    for i, d in enumerate(draws):
        sim.reset_one(i, d)
    pol = RandomPolicy(variant, seed=1)
    for _ in range(60):
        ap, av = pol.act(np.zeros((n_envs, 1)), np.zeros((n_envs, 1)))
        sim.step(ap, av)
        (o_ped, o_veh), (ref_ped, ref_veh) = sim.observe(), _observations_through_the_tables(sim)
        np.testing.assert_allclose(o_ped, ref_ped, rtol=0, atol=1e-12)
        np.testing.assert_allclose(o_veh, ref_veh, rtol=0, atol=1e-12)
    raw = sim.raw_features()
    # Each row holds the quantity its name says (the matrix is built positionally).
    named = {"t": sim.t, "ped_x": sim.ped.x, "ped_y": sim.ped.y, "ped_speed": sim.gait.speed,
             "ped_heading": sim.ped.heading, "gaze": sim.ped.gaze,
             "step_time_left": sim.gait.step_time_left, "veh_x": sim.veh.x,
             "veh_speed": sim.veh.speed, "veh_accel": sim.veh.accel,
             "veh_target_accel": sim.veh.target, "veh_x_est": sim.percept.veh_x_est,
             "veh_x_var": sim.percept.veh_x_var, "veh_speed_var": sim.percept.veh_speed_var,
             "veh_speed_est": sim.percept.veh_speed_est,
             "ped_x_est": sim.percept.ped_est[:, 0], "ped_y_est": sim.percept.ped_est[:, 1],
             "ped_vx_est": sim.percept.ped_est[:, 2], "ped_vy_est": sim.percept.ped_est[:, 3],
             "ped_x_var": sim.percept.ped_var[:, 0], "ped_y_var": sim.percept.ped_var[:, 1],
             "ped_vx_var": sim.percept.ped_var[:, 2], "ped_vy_var": sim.percept.ped_var[:, 3],
             # per-episode rows: what was drawn at reset, not what the sim stored
             "w_ped": [d.individual["w_ped"] for d in draws],
             "nu_veh": [d.individual["nu_veh"] for d in draws],
             "mu_nu_ped": [d.population.mu["nu_ped"] for d in draws],
             "sigma_w_ped": [d.population.sigma["w_ped"] for d in draws]}
    for name, value in named.items():
        np.testing.assert_array_equal(raw[name], value, err_msg=name)
    np.testing.assert_array_equal(raw["veh_speed_est"], -sim.percept.vel[:, 0])  # a speed, not a velocity
    if not get_variant(variant).noise:
        np.testing.assert_array_equal(raw["veh_speed_est"], sim.veh.speed)
    np.testing.assert_array_equal(raw["nu_ped"], [d.individual["nu_ped"] for d in draws])
    np.testing.assert_array_equal(raw["sigma_w_veh"], [d.population.sigma["w_veh"] for d in draws])
    for name in ("nu_ped", "mu_w_veh"):
        np.testing.assert_array_equal(sim.episode_value(name), raw[name], err_msg=name)
    with pytest.raises(KeyError, match="unknown per-episode value 'nu'"):
        sim.episode_value("nu")


@pytest.mark.parametrize("variant", ["NC", "MC", "VC", "VMC"])
def test_observations_inside_their_box(variant: str) -> None:
    env = CrossingEnv(variant)
    obs, _ = env.reset(seed=3)
    pol = RandomPolicy(variant, seed=4)
    for _ in range(400):
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), (a, o)
        if not env.agents:
            obs, _ = env.reset()
            continue
        ap, av = pol.act(np.zeros((1, 1)), np.zeros((1, 1)))
        obs, *_ = env.step({a: (ap[0] if a == PED else av[0]) for a in env.agents})


# --- collisions ----------------------------------------------------------------------------
def test_vehicle_through_standing_pedestrian_is_a_collision() -> None:
    env = CrossingEnv("NC")
    start = StartState(ped_x=0.0, ped_y=0.0, ped_speed=0.0, ped_heading=0.0, veh_x=15.0, veh_speed=10.0)
    env.reset(seed=0, options={"start_state": start})
    obs, rew, term, trunc, info = run(env, ped_action(env, 0.0), np.array([0.0]), 100)
    assert info[PED]["collision"] and info[VEH]["collision"]
    assert term == {PED: True, VEH: True} and not any(trunc.values())
    assert info[PED]["reward_terms"]["collision"] == -40.0
    assert info[VEH]["reward_terms"]["collision"] == -40.0
    assert env.agents == []
    # front bumper (x - 2.25) met the pedestrian's edge (0.25): x_centre <= 2.5 m
    assert env.sim.veh.x[0] <= 2.5 + 1e-9 and env.sim.veh.x[0] > 2.5 - 10.0 * 0.1 - 1e-9


def test_pass_with_0p3m_clearance_is_no_collision() -> None:
    env = CrossingEnv("NC")
    # centre distance = 0.9 (half width) + 0.25 (radius) + 0.3 clearance
    y = -(0.9 + 0.25 + 0.3)
    start = StartState(ped_x=0.0, ped_y=y, ped_speed=0.0, ped_heading=0.0, veh_x=15.0, veh_speed=10.0)
    env.reset(seed=0, options={"start_state": start})
    collided = False
    for _ in range(40):
        acts = {a: (ped_action(env, 0.0) if a == PED else np.array([0.0])) for a in env.agents}
        _, rew, term, _, info = env.step(acts)
        collided |= info[PED]["collision"]
        if VEH not in env.agents:
            break
    assert not collided
    assert VEH not in env.agents and PED in env.agents  # the vehicle passed and left


# --- motor constraints ----------------------------------------------------------------------
@pytest.mark.parametrize("variant,retargetable", [("NC", True), ("MC", False), ("VMC", False)])
def test_ballistic_step_cannot_be_retargeted(variant: str, retargetable: bool) -> None:
    env = CrossingEnv(variant, population=fixed_population())
    start = StartState(0.0, -6.0, 1.0, 0.0, veh_x=30.0, veh_speed=0.0)
    env.reset(seed=1, options={"start_state": start})
    run(env, ped_action(env, 2.0), np.array([0.0]), 1)  # start a step towards 2 m/s
    v1 = env.sim.gait.speed[0]
    run(env, ped_action(env, 0.0), np.array([0.0]), 1)  # mid-step: ask to stop
    v2 = env.sim.gait.speed[0]
    if retargetable:
        assert v1 == pytest.approx(2.0) and v2 == pytest.approx(0.0)
    else:
        assert 1.0 < v1 < v2 < 2.0  # still accelerating towards the first target


@pytest.mark.parametrize("w", [1.0, 2.0, 5.0])
def test_lowpass_covers_its_share_of_a_step_after_n_steps(w: float) -> None:
    env = CrossingEnv("MC", population=fixed_population(w_veh=w))
    start = StartState(-8.0, -6.0, 0.0, 0.0, veh_x=35.0, veh_speed=12.0)
    env.reset(seed=2, options={"start_state": start})
    for n in range(1, 8):
        run(env, ped_action(env, 0.0), np.array([-4.0]), 1)
        expected = -4.0 * (1.0 - (1.0 - 1.0 / w) ** n)
        assert env.sim.veh.accel[0] == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_without_lowpass_acceleration_is_instant() -> None:
    env = CrossingEnv("NC")
    env.reset(seed=2, options={"start_state": StartState(-8.0, -6.0, 0.0, 0.0, 35.0, 12.0)})
    run(env, ped_action(env, 0.0), np.array([-4.0]), 1)
    assert env.sim.veh.accel[0] == -4.0
    assert env.sim.veh.speed[0] == pytest.approx(12.0 - 0.4)


def test_walking_effort_is_charged_once_per_step_in_motor_variants() -> None:
    env = CrossingEnv("MC", population=fixed_population(w_ped=0.3))
    env.reset(seed=0, options={"start_state": StartState(0.0, -6.0, 1.0, 0.0, 40.0, 0.0)})
    walk = []
    for _ in range(20):
        _, _, _, _, info = env.step({PED: ped_action(env, 1.6), VEH: np.array([0.0])})
        walk.append(info[PED]["reward_terms"]["walk"])
    charged = [w for w in walk if w != 0.0]
    # T_step(1.6 m/s) = 1.6^-0.58 = 0.761 s -> a new step every 8 control steps
    assert len(charged) == 3 and all(w < 0 for w in charged)
    env_nc = CrossingEnv("NC")
    env_nc.reset(seed=0, options={"start_state": StartState(0.0, -6.0, 1.0, 0.0, 40.0, 0.0)})
    _, _, _, _, info = env_nc.step({PED: ped_action(env_nc, 1.6), VEH: np.array([0.0])})
    assert info[PED]["reward_terms"]["walk"] == 0.0


# --- visual constraints ----------------------------------------------------------------------
def test_looking_at_the_vehicle_lowers_the_pedestrians_uncertainty() -> None:
    var = {}
    # From the paper's blind start (gaze 0 at reset), so only the gaze chosen here informs.
    for label, gaze in (("at", math.radians(90)), ("away", math.radians(-90))):
        env = CrossingEnv("VC", config=SimConfig(initial_belief="paper"),
                          population=fixed_population(nu_ped=0.05))
        # pedestrian faces +y; the vehicle is to its right (+x): gaze +90 deg looks at it
        env.reset(seed=5, options={"start_state": StartState(0.0, -5.0, 0.0, 0.0, 25.0, 0.0)})
        run(env, ped_action(env, 0.0, gaze=gaze), np.array([0.0]), 15)
        var[label] = env.sim.percept.veh_x_var[0]
    assert var["at"] < 0.2 * var["away"]


@pytest.mark.parametrize("eye_height", [1.0, 1.6])
def test_eq1_uses_the_scenes_eye_height(eye_height: float) -> None:
    """The eye camera and eq. (1) share one height: a lower eye sees depth worse."""
    cfg = SimConfig(dims=AgentDims(ped_eye_height=eye_height))
    env = CrossingEnv("VC_noise", config=cfg)  # noise alone: veh_x_var is the eq. (1) variance
    env.reset(seed=3, options={"start_state": StartState(0.0, -4.0, 1.2, 0.0, 30.0, 10.0)})
    s = env.sim
    d = math.hypot(s.ped.x[0] - s.veh.x[0], s.ped.y[0] - s.veh.y[0])
    sd = position_noise_sd(abs(s.veh.x[0]), d, eye_height, s.episode_value("nu_ped")[0])
    assert s.percept.veh_x_var[0] == pytest.approx(max(sd, 1e-3) ** 2, rel=1e-12)
    assert env.sim.scene.model.body("pedestrian_head").pos[2] == pytest.approx(eye_height)


def test_without_noise_the_vehicle_is_seen_exactly() -> None:
    env = CrossingEnv("NC")
    env.reset(seed=0)
    run(env, ped_action(env, 1.0), np.array([0.5]), 5)
    assert env.sim.percept.veh_x_est[0] == env.sim.veh.x[0]
    assert env.sim.percept.veh_x_var[0] == 0.0


# --- rewards, goals, seeding ---------------------------------------------------------------
@pytest.mark.parametrize("variant", ["NC", "MC", "VC", "VMC"])
def test_reward_terms_add_up(variant: str) -> None:
    env = CrossingEnv(variant)
    env.reset(seed=11)
    pol = RandomPolicy(variant, seed=12)
    for _ in range(600):
        if not env.agents:
            env.reset()
        ap, av = pol.act(np.zeros((1, 1)), np.zeros((1, 1)))
        _, rew, _, _, info = env.step({a: (ap[0] if a == PED else av[0]) for a in env.agents})
        for a in rew:
            assert rew[a] == pytest.approx(sum(info[a]["reward_terms"].values()), abs=1e-12)


def test_arrival_rewards_and_agents_leave_at_their_goals() -> None:
    env = CrossingEnv("NC")
    # pedestrian already on the road, vehicle far: the pedestrian crosses first
    env.reset(seed=0, options={"start_state": StartState(0.0, -1.0, 1.5, 0.0, 30.0, 10.0)})
    _, rew, term, _, info = env.step({PED: ped_action(env, 2.0), VEH: np.array([0.0])})
    t_arrive = None
    while PED in env.agents:
        _, rew, term, _, info = env.step({PED: ped_action(env, 2.0), VEH: np.array([0.0])})
        t_arrive = info[PED]["t"]
    assert term[PED] and info[PED]["ped_at_goal"]
    assert info[PED]["reward_terms"]["arrive"] == pytest.approx(40.0 - 0.5 * t_arrive)
    assert env.agents == [VEH]
    while env.agents:
        _, rew, term, _, info = env.step({VEH: np.array([0.0])})
    assert info[VEH]["veh_at_goal"] and rew[VEH] == pytest.approx(40.0 - 0.5 * info[VEH]["t"])


def test_nonyield_penalty_when_entering_the_zone_with_a_waiting_pedestrian() -> None:
    env = CrossingEnv("NC")
    env.reset(seed=0, options={"start_state": StartState(0.5, -2.5, 0.0, 0.0, 20.0, 8.0)})
    pens = []
    while VEH in env.agents:
        _, rew, _, _, info = env.step({PED: ped_action(env, 0.0), VEH: np.array([0.0])})
        pens.append(info[VEH]["reward_terms"]["nonyield"])
    assert pens.count(-30.0) == 1
    # far from the crossing (6 m away along x), the pedestrian needs no yielding
    env.reset(seed=0, options={"start_state": StartState(-6.0, -2.5, 0.0, 0.0, 20.0, 8.0)})
    while VEH in env.agents:
        _, rew, _, _, info = env.step({PED: ped_action(env, 0.0), VEH: np.array([0.0])})
        assert info[VEH]["reward_terms"]["nonyield"] == 0.0


def test_time_limit_truncates_both() -> None:
    env = CrossingEnv("NC")
    env.reset(seed=0, options={"start_state": StartState(0.0, -6.0, 0.0, 0.0, 30.0, 0.0)})
    out = run(env, ped_action(env, 0.0), np.array([0.0]), 1000)
    _, _, term, trunc, info = out
    assert trunc == {PED: True, VEH: True} and not any(term.values())
    assert info[PED]["t"] == pytest.approx(20.0)


@pytest.mark.parametrize("variant", ["NC", "VMC"])
def test_same_seed_same_episode(variant: str) -> None:
    def episode(seed: int) -> np.ndarray:
        env = CrossingEnv(variant)
        env.reset(seed=seed)
        pol = RandomPolicy(variant, seed=99)
        states = [env.state()]
        while env.agents:
            ap, av = pol.act(np.zeros((1, 1)), np.zeros((1, 1)))
            obs, *_ = env.step({a: (ap[0] if a == PED else av[0]) for a in env.agents})
            states.append(np.concatenate([env.state(), *obs.values()]))
        return np.concatenate(states)

    a, b, c = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


# --- bad input -----------------------------------------------------------------------------
def test_bad_actions_raise_naming_agent_and_problem() -> None:
    env = CrossingEnv("VMC")
    env.reset(seed=0)
    good = {PED: np.array([1.0, 0.0, 0.0]), VEH: np.array([0.0])}
    with pytest.raises(ValueError, match="pedestrian.*NaN"):
        env.step({**good, PED: np.array([np.nan, 0.0, 0.0])})
    with pytest.raises(ValueError, match="vehicle.*shape"):
        env.step({**good, VEH: np.array([0.0, 1.0])})
    with pytest.raises(ValueError, match="unknown agent 'cyclist'"):
        env.step({**good, "cyclist": np.array([0.0])})


def test_out_of_range_actions_are_clipped() -> None:
    env = CrossingEnv("NC")
    env.reset(seed=0, options={"start_state": StartState(0.0, -6.0, 1.0, 0.0, 30.0, 10.0)})
    env.step({PED: np.array([10.0, 3.0]), VEH: np.array([-50.0])})
    assert env.sim.gait.speed[0] == pytest.approx(2.5)
    assert env.sim.ped.heading[0] == pytest.approx(math.radians(30))
    assert env.sim.veh.accel[0] == pytest.approx(-5.0)


# --- numerical health --------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["NC", "MC", "VC", "VMC"])
def test_no_nan_or_inf_over_25000_random_steps(variant: str) -> None:
    """25,000 random joint steps per variant (100,000 across the four), through the
    batched core that CrossingEnv wraps; observations, rewards and terms all finite."""
    n_envs = 50
    sim = BatchSim(n_envs, get_variant(variant))
    sampler = EmbeddedStartSampler()
    rngs = [np.random.default_rng(1000 + i) for i in range(n_envs)]
    for i in range(n_envs):
        sim.reset_one(i, draw_episode(rngs[i], sampler, sim.cfg.max_steps))
    pol = RandomPolicy(variant, seed=0)
    steps = 0
    while steps < 25_000:
        ap, av = pol.act(np.zeros((n_envs, 1)), np.zeros((n_envs, 1)))
        info = sim.step(ap, av)
        o_ped, o_veh = sim.observe()
        assert np.all(np.isfinite(o_ped)) and np.all(np.isfinite(o_veh))
        # The observations are clipped to [0, 1], which would hide an inf: check the
        # physical features (state, beliefs and their variances) before scaling too.
        raw = sim.raw_features()
        assert all(np.all(np.isfinite(v)) for v in raw.values()), \
            [k for k, v in raw.items() if not np.all(np.isfinite(v))]
        assert np.all(np.isfinite(info.ped_reward)) and np.all(np.isfinite(info.veh_reward))
        for terms in (info.ped_terms, info.veh_terms):
            assert all(np.all(np.isfinite(v)) for v in terms.values())
        steps += int(np.sum(~sim.ended | info.ended))
        for i in np.flatnonzero(sim.ended):
            sim.reset_one(i, draw_episode(rngs[i], sampler, sim.cfg.max_steps))
