"""Context road users in the simulator (issue 31, deliverable 2): replayed bodies that the
vehicle can hit (MuJoCo decides, the collision is counted and penalised), that vanish where
their log ends, and the nearest K context pedestrians ahead in the lane in the driver's
observation, through the variant's perception. Physical terms first, shapes second."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco import CrossingEnv
from pedmujoco.humans.perception import BatchKalman, KalmanBelief
from pedmujoco.humans.vision import position_noise_sd
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.batch_reset import reset_many
from pedmujoco.task.observations import context_features, vehicle_features
from pedmujoco.task.variants import VARIANTS, get_variant
from pedmujoco.world.context import KIND_PED, KIND_VEH, ContextReplay
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

CFG = SimConfig(context_k=4)
DIMS = CFG.dims
T = CFG.max_steps + 1
SPEED = 10.0  # m/s, the vehicle's constant speed
# The main pedestrian stands on the far pavement, well away from the vehicle's path.
START = StartState(ped_x=-15.0, ped_y=-6.0, ped_speed=0.0, ped_heading=0.0, veh_x=25.0, veh_speed=SPEED)


def standing(points: list[tuple[float, float]], kinds: list[int] | None = None,
             until_step: list[int | None] | None = None) -> ContextReplay:
    """Context bodies standing at ``points`` (m), their log ending before ``until_step``."""
    m = len(points)
    pos = np.repeat(np.array(points, dtype=float)[None], T, axis=0)
    valid = np.ones((T, m), dtype=bool)
    for j, end in enumerate(until_step or [None] * m):
        if end is not None:
            valid[end:, j] = False
    return ContextReplay.make(kinds or [KIND_PED] * m, pos, CFG.dt, valid)


def drive(context: ContextReplay, variant: str = "NC", steps: int = 60, cfg: SimConfig = CFG
          ) -> tuple[BatchSim, list]:
    """One episode: the vehicle at constant speed (target acceleration 0), the pedestrian still."""
    sim = BatchSim(1, get_variant(variant), cfg)
    d = draw_episode(np.random.default_rng(0), EmbeddedStartSampler(), cfg.max_steps, start=START,
                     n_context_peds=context.n_peds)
    sim.reset_one(0, d, context)
    infos = []
    ped_action = np.zeros((1, len(sim.action_bounds.ped_low)))
    for _ in range(steps):
        infos.append(sim.step(ped_action, np.zeros((1, 1))))
        if sim.ended[0]:
            break
    return sim, infos


def test_mujoco_reports_the_contact_of_the_vehicle_with_a_context_body() -> None:
    scene = CrossingScene(context_slots=2)
    front = 5.0 - DIMS.veh_length / 2  # m, the vehicle's front at x = 5
    touching = front - DIMS.ped_radius + 0.05
    clear = front - DIMS.ped_radius - 0.3
    hits = scene.context_contacts(5.0, 0.0, np.array([KIND_PED, KIND_PED, KIND_VEH, KIND_VEH]),
                                  np.array([touching, clear, 5.0, 5.0 - DIMS.veh_length - 0.3]),
                                  np.array([0.0, 0.0, DIMS.veh_width - 0.05, 0.0]), np.zeros(4))
    assert hits.tolist() == [True, False, True, False]


def test_more_near_context_bodies_than_slots_are_tested_in_rounds() -> None:
    scene = CrossingScene(context_slots=1)
    x = np.array([3.0, 10.0, 4.0])  # the first and last inside the box of a vehicle at x = 4
    assert scene.context_contacts(4.0, 0.0, np.zeros(3, np.int8), x, np.zeros(3), np.zeros(3)).tolist() \
        == [True, False, True]


def test_the_pedestrian_does_not_collide_with_context_bodies() -> None:
    scene = CrossingScene(context_slots=1)
    scene.set_pedestrian(0.0, 0.0, 0.0)
    scene._place_context(KIND_PED, 0, 0.1, 0.0, 0.0)
    scene.set_vehicle(30.0)
    scene.forward()
    assert scene.data.ncon == 0


@pytest.mark.parametrize("variant", ["NC", "VMC"])
def test_a_context_pedestrian_standing_in_the_lane_is_hit_counted_and_penalised(variant: str) -> None:
    sim, infos = drive(standing([(5.0, 0.0)]), variant)
    last = infos[-1]
    assert sim.ended[0] and sim.context is not None and sim.context.collided[0]
    assert last.context_collided is not None and last.context_collided[0]
    assert not sim.collided[0] and not last.collided[0]  # the main pedestrian was not hit
    assert last.veh_terms["collision"][0] == CFG.reward.collision  # as the pedestrian collision
    assert last.ped_terms["collision"][0] == 0.0
    # The contact came when the front reached the body: 25 - 2.25 - 5 - 0.25 = 17.5 m at 10 m/s.
    assert sim.t[0] == pytest.approx(1.8, abs=0.051)
    assert not any(i.context_collided[0] for i in infos[:-1])


def test_a_pass_with_0_3_m_clearance_is_no_collision() -> None:
    y = DIMS.veh_width / 2 + DIMS.ped_radius + 0.3  # m: 0.3 m between the side and the body
    sim, infos = drive(standing([(5.0, y), (5.0, -y)]), steps=60)
    assert sim.context is not None and not sim.context.collided[0]
    assert not sim.collided[0]
    assert all(i.veh_terms["collision"][0] == 0.0 for i in infos)
    assert sim.veh.x[0] < 5.0 - DIMS.veh_length  # it drove past them


def test_a_context_body_whose_log_has_ended_does_not_collide() -> None:
    # The log ends at step 10 (t = 1 s), before the vehicle arrives (t = 1.8 s): it has vanished.
    sim, infos = drive(standing([(5.0, 0.0)], until_step=[10]))
    assert sim.context is not None and not sim.context.collided[0]
    assert sim.veh.x[0] < 5.0 - DIMS.veh_length
    # The same body with a log that lasts is hit (the test above would otherwise prove nothing).
    hit, _ = drive(standing([(5.0, 0.0)], until_step=[30]))
    assert hit.context is not None and hit.context.collided[0]


def test_a_parked_context_vehicle_in_the_lane_is_hit() -> None:
    sim, infos = drive(standing([(2.0, 0.0)], kinds=[KIND_VEH]))
    assert sim.context is not None and sim.context.collided[0]
    assert infos[-1].veh_terms["collision"][0] == CFG.reward.collision


def crossing_through(x: float) -> ContextReplay:
    """A context pedestrian walking across the lane at 1 m/s along ``x`` (m), from y = -3 m."""
    t = np.arange(T) * CFG.dt
    pos = np.stack([np.full(T, x), -3.0 + t], axis=1)[:, None, :]
    return ContextReplay.make([KIND_PED], pos, CFG.dt, np.ones((T, 1), dtype=bool))


@pytest.mark.parametrize("speed, path_x, hit", [(0.0, 3.5, False), (0.05, 3.5, False), (0.5, 3.5, True),
                                                (0.5, 6.5, False)])
def test_only_a_vehicle_driving_into_a_context_pedestrian_hits_it(speed: float, path_x: float,
                                                                   hit: bool) -> None:
    # The pedestrian walks across the lane through the body of a vehicle at x = 5 (front at
    # 2.75 m), in its front half (x = 3.5) or its rear half (6.5): a vehicle that stands was
    # walked into, one that creeps at 0.5 m/s hits it in front and is walked into behind.
    start = StartState(ped_x=-15.0, ped_y=-6.0, ped_speed=0.0, ped_heading=0.0, veh_x=5.0, veh_speed=speed)
    sim = BatchSim(1, get_variant("NC"), CFG)
    ctx = crossing_through(path_x)
    sim.reset_one(0, draw_episode(np.random.default_rng(0), EmbeddedStartSampler(), CFG.max_steps,
                                  start=start, n_context_peds=ctx.n_peds), ctx)
    ped_action = np.zeros((1, len(sim.action_bounds.ped_low)))
    infos = [sim.step(ped_action, np.zeros((1, 1))) for _ in range(60) if not sim.ended[0]]
    assert sim.context is not None and bool(sim.context.collided[0]) is hit
    assert any(i.veh_terms["collision"][0] == CFG.reward.collision for i in infos) is hit
    assert sim.veh.x[0] == pytest.approx(5.0 - speed * sim.t[0], abs=1e-6)  # it kept its speed


def test_the_env_counts_a_context_collision_in_the_infos() -> None:
    env = CrossingEnv("NC", config=CFG)
    env.reset(seed=1, options={"start_state": START, "context": standing([(5.0, 0.0)])})
    for _ in range(40):
        _, rew, term, _, info = env.step({a: np.zeros(env.action_space(a).shape) for a in env.agents})
        if not env.agents:
            break
    assert info["vehicle"]["context_collision"] and not info["vehicle"]["collision"]
    assert rew["vehicle"] == CFG.reward.collision and term["vehicle"]


# --- the driver's observation -----------------------------------------------------------------
def _listed_sim(variant: str = "NC", k: int = 4) -> BatchSim:
    """Vehicle at x = 25 (front 22.75). Pedestrians ahead in the lane 10, 3 and 7 m ahead of the
    front; one behind the vehicle, one beside the lane, one in it but a vehicle (parked 30 m
    ahead), one that has vanished."""
    front = START.veh_x - DIMS.veh_length / 2
    ctx = standing([(front - 10, 0.5), (front - 3, -1.0), (front - 7, 1.5), (START.veh_x + 5, 0.0),
                    (front - 2, 3.5), (front - 30, 0.0), (front - 4, 0.0)],
                   kinds=[KIND_PED] * 5 + [KIND_VEH, KIND_PED], until_step=[None] * 6 + [0])
    cfg = SimConfig(context_k=k)
    sim = BatchSim(1, get_variant(variant), cfg)
    d = draw_episode(np.random.default_rng(0), EmbeddedStartSampler(), cfg.max_steps, start=START,
                     n_context_peds=ctx.n_peds)
    sim.reset_one(0, d, ctx)
    return sim


def test_the_driver_lists_the_nearest_context_pedestrians_ahead_in_its_lane_nearest_first() -> None:
    sim = _listed_sim()
    raw = sim.raw_features()
    front = START.veh_x - DIMS.veh_length / 2
    assert [raw[f"ctx{j}_present"][0] for j in range(1, 5)] == [1.0, 1.0, 1.0, 0.0]
    assert [raw[f"ctx{j}_x_est"][0] for j in range(1, 4)] == [front - 3, front - 7, front - 10]
    assert [raw[f"ctx{j}_y_est"][0] for j in range(1, 4)] == [-1.0, 1.5, 0.5]
    obs = sim.observe()[1][0]
    names = sim.veh_norm.names
    pad = [i for i, n in enumerate(names) if n.startswith("ctx4_")]
    assert np.all(obs[pad] == 0.0)  # padding: every feature 0, the mask too
    assert obs[names.index("ctx1_present")] == 1.0
    # The observation is the feature table's Normaliser applied to the raw features.
    np.testing.assert_allclose(obs, sim.veh_norm(raw)[0], atol=1e-12)


def test_k_caps_the_list_and_more_slots_than_pedestrians_are_padded() -> None:
    two = _listed_sim(k=2).raw_features()
    front = START.veh_x - DIMS.veh_length / 2
    assert [two[f"ctx{j}_x_est"][0] for j in (1, 2)] == [front - 3, front - 7]
    eight = _listed_sim(k=8).raw_features()
    assert [eight[f"ctx{j}_present"][0] for j in range(1, 9)] == [1.0] * 3 + [0.0] * 5


def test_a_pedestrian_the_vehicle_has_passed_leaves_the_list() -> None:
    front = START.veh_x - DIMS.veh_length / 2
    # In the lane, but clear of the vehicle's side (its half width 0.9 m + 0.25 m): not hit.
    sim, _ = drive(standing([(front - 3, 1.5), (front - 7, -1.5), (front - 10, 1.4)]), steps=8)
    assert not sim.ended[0]  # 8 steps at 10 m/s: 8 m, past the pedestrians 3 m and 7 m ahead
    raw = sim.raw_features()
    assert [raw[f"ctx{j}_present"][0] for j in range(1, 5)] == [1.0, 0.0, 0.0, 0.0]
    assert raw["ctx1_x_est"][0] == front - 10


@pytest.mark.parametrize("variant", ["VC_noise", "VMC"])
def test_in_the_v_variants_the_driver_perceives_the_context_as_the_main_pedestrian(variant: str) -> None:
    sim = _listed_sim(variant)
    raw = sim.raw_features()
    front = START.veh_x - DIMS.veh_length / 2
    nu = sim.episode_value("nu_veh")[0]
    for j, (x, y) in enumerate([(front - 3, -1.0), (front - 7, 1.5), (front - 10, 0.5)], start=1):
        d = np.hypot(x - START.veh_x, y)
        sd = max(float(position_noise_sd(y, d, DIMS.driver_eye_height, nu)), 1e-3)  # eq. (1)
        assert raw[f"ctx{j}_x_var"][0] == pytest.approx(sd * sd, rel=1e-9)  # the first observation's
        assert abs(raw[f"ctx{j}_x_est"][0] - x) < 6 * sd + 1e-9
    if variant == "VMC":  # the Kalman belief: the variance shrinks as observations come
        before = raw["ctx1_x_var"][0]
        for _ in range(3):
            sim.step(np.zeros((1, len(sim.action_bounds.ped_low))), np.zeros((1, 1)))
        assert sim.raw_features()["ctx1_x_var"][0] < before


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_observation_width_changes_only_with_context_k(variant: str) -> None:
    v = get_variant(variant)
    assert len(BatchSim(1, v).veh_norm.names) == len(vehicle_features(v))
    with_ctx = BatchSim(1, v, SimConfig(context_k=8)).veh_norm.names
    assert len(with_ctx) == len(vehicle_features(v)) + len(context_features(v, CFG.extent, 8))
    assert len(with_ctx) == len(vehicle_features(v)) + 8 * (9 if v.noise else 5)


def test_context_in_a_run_without_context_is_refused() -> None:
    sim = BatchSim(1, get_variant("NC"))
    d = draw_episode(np.random.default_rng(0), EmbeddedStartSampler(), sim.cfg.max_steps, n_context_peds=1)
    with pytest.raises(ValueError, match="context_k"):
        sim.reset_one(0, d, standing([(0.0, 0.0)]))
    env = CrossingEnv("NC")
    with pytest.raises(ValueError, match="context_k"):
        env.reset(seed=0, options={"context": standing([(0.0, 0.0)])})


def test_context_noise_is_drawn_after_every_other_draw() -> None:
    sampler = EmbeddedStartSampler()
    plain = draw_episode(np.random.default_rng(5), sampler, 200)
    ctx = draw_episode(np.random.default_rng(5), sampler, 200, n_context_peds=3)
    np.testing.assert_array_equal(plain.noise_z, ctx.noise_z)
    assert plain.individual == ctx.individual and plain.context_noise_z is None
    assert ctx.context_noise_z is not None and ctx.context_noise_z.shape == (201, 3, 2)


def test_context_k_is_saved_only_when_set() -> None:
    assert "context_k" not in SimConfig().to_dict()
    assert SimConfig.from_dict(SimConfig(context_k=8).to_dict()).context_k == 8
    with pytest.raises(ValueError, match="context_k"):
        SimConfig(context_k=-1)


def test_a_checkpoint_with_context_continues_exactly() -> None:
    sim = _listed_sim("VMC")
    for _ in range(3):
        sim.step(np.zeros((1, 3)), np.zeros((1, 1)))
    twin = BatchSim(1, get_variant("VMC"), SimConfig(context_k=4))
    twin.load_state_dict(sim.state_dict())
    for _ in range(5):
        a, b = sim.step(np.zeros((1, 3)), np.zeros((1, 1))), twin.step(np.zeros((1, 3)), np.zeros((1, 1)))
        np.testing.assert_array_equal(a.veh_reward, b.veh_reward)
    np.testing.assert_array_equal(sim.observe()[1], twin.observe()[1])
    with pytest.raises(ValueError, match="context"):
        BatchSim(1, get_variant("VMC")).load_state_dict(sim.state_dict())


def test_reset_many_with_contexts_is_reset_one_per_episode() -> None:
    ctxs = [standing([(5.0, 1.5), (9.0, -1.5)]), None, standing([(2.0, 3.0)], kinds=[KIND_VEH])]
    draws = [draw_episode(np.random.default_rng(i), EmbeddedStartSampler(), CFG.max_steps,
                          n_context_peds=c.n_peds if c else 0) for i, c in enumerate(ctxs)]
    one, many = BatchSim(3, get_variant("VMC"), CFG), BatchSim(3, get_variant("VMC"), CFG)
    for i, (d, c) in enumerate(zip(draws, ctxs, strict=True)):
        one.reset_one(i, d, c)
    reset_many(many, [0, 1, 2], draws, ctxs)
    for _ in range(5):
        a, b = one.step(np.zeros((3, 3)), np.zeros((3, 1))), many.step(np.zeros((3, 3)), np.zeros((3, 1)))
        np.testing.assert_array_equal(a.veh_reward, b.veh_reward)
    np.testing.assert_array_equal(one.observe()[1], many.observe()[1])


def test_reset_diagonal_is_reset_with_a_diagonal_covariance() -> None:
    a, b = BatchKalman(4, 2, 0.1, 1.0), BatchKalman(4, 2, 0.1, 1.0)
    idx = np.array([1, 3])
    pos, vel = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[0.1, 0.2], [0.3, 0.4]])
    pv, vv = np.array([[0.5, 0.5], [0.2, 0.2]]), np.array([[0.09, 0.09], [0.09, 0.09]])
    a.reset_diagonal(idx, pos, vel, pv, vv)
    cov = np.zeros((2, 4, 4))
    cov[:, [0, 1, 2, 3], [0, 1, 2, 3]] = np.c_[pv, vv]
    b.reset(idx, np.c_[pos, vel], cov)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)


def test_the_context_kalman_belief_is_filterpys_on_the_same_observations() -> None:
    """VMC: the driver's belief of a context pedestrian is the reference filter (filterpy) fed the
    eq. (1) observations the simulator draws, started as the main pedestrian's is."""
    front = START.veh_x - DIMS.veh_length / 2
    ctx = standing([(front - 12, 1.5)])
    sim = BatchSim(1, get_variant("VMC"), CFG)
    d = draw_episode(np.random.default_rng(4), EmbeddedStartSampler(), CFG.max_steps, start=START,
                     n_context_peds=ctx.n_peds)
    sim.reset_one(0, d, ctx)
    assert d.context_noise_z is not None and d.context_belief_z is not None
    truth, nu = np.array([front - 12, 1.5]), sim.episode_value("nu_veh")[0]

    def observation(k: int) -> tuple[np.ndarray, float]:
        dist = np.hypot(truth[0] - sim.veh.x[0], truth[1])
        sd = max(float(position_noise_sd(truth[1], dist, DIMS.driver_eye_height, nu)), 1e-3)
        return truth + sd * d.context_noise_z[k, 0], sd

    z0, sd0 = observation(0)
    vsd = CFG.ped_speed_belief_sd
    ref = KalmanBelief(2, CFG.dt, CFG.ped_accel_sd, np.r_[z0, vsd * d.context_belief_z[0]],
                       np.diag([sd0**2, sd0**2, vsd**2, vsd**2]))
    for k in range(1, 6):
        sim.step(np.zeros((1, 3)), np.zeros((1, 1)))
        z, sd = observation(k)
        ref.predict()
        ref.update(z, sd)
    raw = sim.raw_features()
    got = [raw[f"ctx1_{n}"][0] for n in ("x_est", "y_est", "vx_est", "vy_est")]
    np.testing.assert_allclose(got, ref.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([raw["ctx1_x_var"][0], raw["ctx1_vy_var"][0]], np.diag(ref.P)[[0, 3]],
                               rtol=1e-9)


@pytest.mark.parametrize("variant", ["NC", "VMC"])
def test_a_reset_replaces_the_previous_context_entirely(variant: str) -> None:
    """An episode slot reused with fewer pedestrians, a shorter replay or none keeps nothing of
    the context before: no stale pedestrian is listed, no stale body is hit."""
    front = START.veh_x - DIMS.veh_length / 2
    sim, _ = drive(standing([(front - 3, 1.5), (front - 6, -1.5), (front - 9, 1.4)]), variant, steps=1)
    d = draw_episode(np.random.default_rng(1), EmbeddedStartSampler(), CFG.max_steps, start=START,
                     n_context_peds=1)
    short = ContextReplay.make([KIND_VEH, KIND_PED], np.array([[[-30.0, 5.0], [front - 5, 1.5]]] * 20),
                               CFG.dt)  # 20 steps only, the vehicle first: reordered
    sim.reset_one(0, d, short)
    raw = sim.raw_features()
    assert [raw[f"ctx{j}_present"][0] for j in range(1, 5)] == [1.0, 0.0, 0.0, 0.0]
    assert abs(raw["ctx1_x_est"][0] - (front - 5)) < 1.0
    for _ in range(25):  # past the replay's 20 steps: nobody left
        sim.step(np.zeros((1, len(sim.action_bounds.ped_low))), np.full((1, 1), -5.0))
    assert sim.raw_features()["ctx1_present"][0] == 0.0
    d = draw_episode(np.random.default_rng(2), EmbeddedStartSampler(), CFG.max_steps, start=START)
    sim.reset_one(0, d)
    assert sim.raw_features()["ctx1_present"][0] == 0.0
    assert sim.context is not None and not sim.context.collided[0]
