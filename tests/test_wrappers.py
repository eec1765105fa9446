"""Single-agent Gymnasium envs and scripted partners: the Gymnasium API checker passes,
SB3 PPO trains on them, the scripted IDM driver yields as a driver must, and a bad
partner is refused with a message that says why."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pedmujoco  # noqa: F401  # registers the ids
import pedmujoco.views.render as R
from pedmujoco.envs.env import PED, VEH
from pedmujoco.envs.policy import ConstantPolicy, RandomPolicy
from pedmujoco.envs.registration import env_ids
from pedmujoco.envs.scripted import STOP_MARGIN, CrossingPedestrian, YieldingDriver
from pedmujoco.envs.wrappers import SingleAgentCrossingEnv, env_id, single_agent
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import VARIANTS
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import StartState
from pedmujoco.world.zones import ped_at_goal


def _gl_available() -> bool:
    try:
        R.make_renderer(CrossingScene().model, 64, 48).close()
        return True
    except R.GLUnavailable:
        return False


# --- registration and the Gymnasium API -------------------------------------------------
def test_every_variant_has_both_ids_registered() -> None:
    for v in VARIANTS:
        for agent in ("Pedestrian", "Vehicle"):
            assert f"pedmujoco/{agent}-{v}-v0" in gym.registry
    assert len(env_ids()) == 2 * len(VARIANTS)
    # An id makes the env it names: learner and variant.
    env = gym.make(env_id("vehicle", "VC_gaze")).unwrapped
    assert isinstance(env, SingleAgentCrossingEnv)
    assert env.agent == VEH and env.variant.name == "VC_gaze" and env.env.variant.acuity


@pytest.mark.parametrize("gid", ["pedmujoco/Pedestrian-VMC-v0", "pedmujoco/Vehicle-VMC-v0"])
def test_single_agent_envs_pass_gymnasium_check_env(gid: str) -> None:
    env = gym.make(gid)
    with warnings.catch_warnings():
        # The one advisory warning: physical (not [-1, 1]) action Boxes, by design.
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space.*")
        check_env(env.unwrapped, skip_render_check=not _gl_available())
    env.close()


def test_spaces_are_the_learners_own() -> None:
    ped = single_agent("VMC", "pedestrian")
    veh = single_agent("VMC", "vehicle")
    assert ped.action_space.shape == (3,) and veh.action_space.shape == (1,)  # speed, turn, gaze
    assert ped.observation_space.shape == ped.env.observation_space(PED).shape
    assert veh.observation_space.shape == veh.env.observation_space(VEH).shape
    assert single_agent("NC", "pedestrian").action_space.shape == (2,)  # no gaze without acuity


def test_sb3_ppo_trains_on_the_pedestrian_env() -> None:
    from stable_baselines3 import PPO

    env = gym.make("pedmujoco/Pedestrian-VMC-v0")
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2,
                policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu", verbose=0)
    model.learn(2048)
    assert model.num_timesteps >= 2048
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


# --- partners -------------------------------------------------------------------------------
def _drive(var: str, start: StartState, seed: int = 3) -> tuple[SingleAgentCrossingEnv, list[float], dict]:
    """A standing pedestrian learner against the IDM driver; the vehicle's front x per step."""
    env = single_agent(var, "pedestrian", "idm")
    env.reset(seed=seed, options={"start_state": start})
    sim, dims = env.env.sim, env.env.config.dims
    fronts = [float(sim.veh.x[0]) - dims.veh_length / 2]
    stand = np.zeros(env.action_space.shape)
    while True:
        _, _, term, trunc, info = env.step(stand)
        fronts.append(float(sim.veh.x[0]) - dims.veh_length / 2)
        if term or trunc:
            return env, fronts, info


@pytest.mark.parametrize("var", ["NC", "VMC"])
@pytest.mark.parametrize("veh_x, veh_speed", [(30.0, 13.0), (15.0, 8.0)])
def test_idm_driver_stops_before_the_zebra_for_a_pedestrian_standing_on_it(
        var: str, veh_x: float, veh_speed: float) -> None:
    """Pedestrian standing on the zebra (x = 0, in the lane); the vehicle has room to stop
    (v^2 / 2|a_min| < gap). It comes to rest with its front before the zebra's near edge
    (x = +Z/2) and waits there: no collision, the time limit ends the episode. In VMC the
    driver sees the pedestrian through noise, a Kalman filter and its low-pass."""
    env, fronts, info = _drive(var, StartState(0.0, -0.5, 0.0, 0.0, veh_x, veh_speed))
    half_zebra = env.env.config.geometry.crossing_width / 2
    assert not info["collision"]
    assert min(fronts) > half_zebra  # never entered the zebra
    assert min(fronts) < half_zebra + STOP_MARGIN + 1.0  # but drove up to the stop line
    assert env.env.sim.veh.speed[0] < 0.05  # m/s: at rest
    assert info["t"] == pytest.approx(env.env.config.max_time)  # waited to the time limit


def test_idm_driver_does_not_stop_for_a_pedestrian_far_from_the_crossing() -> None:
    """A pedestrian standing 8 m upstream of the zebra, 4 m behind the kerb, is not one the
    driver must yield to (zones.ped_near_crossing): the vehicle drives through."""
    _, fronts, info = _drive("NC", StartState(-8.0, -5.75, 0.0, 0.0, 30.0, 10.0))
    assert info["veh_at_goal"] and not info["collision"]
    assert fronts[-1] < -1.5  # m: the front has passed the zebra's far edge


def test_idm_driver_drives_on_once_the_pedestrian_has_crossed() -> None:
    """The scripted pedestrian walks across while the IDM driver waits; then it drives on
    and both reach their goals without a collision (two scripted partners, one env)."""
    env = single_agent("NC", "vehicle", CrossingPedestrian("NC"))
    idm = YieldingDriver("NC")
    obs, _ = env.reset(seed=0, options={"start_state": StartState(0.0, -2.5, 1.2, 0.0, 25.0, 10.0)})
    last = env._last_obs
    min_speed = np.inf
    while True:
        _, a_veh = idm.act(last[PED][None], last[VEH][None])
        obs, _, term, trunc, info = env.step(a_veh[0])
        min_speed = min(min_speed, float(env.env.sim.veh.speed[0]))
        if term or trunc:
            break
    assert info["veh_at_goal"] and not info["collision"]
    assert bool(ped_at_goal(env.env.sim.ped.y, env.env.config.geometry)[0])
    assert min_speed < 3.0  # m/s: it slowed down for the pedestrian


def test_crossing_pedestrian_walks_to_the_zebra_and_across() -> None:
    """Starting 6 m beside the zebra, heading away from it, the scripted pedestrian reaches
    the far lane edge inside the zebra's x range (it crosses on the zebra)."""
    env = single_agent("NC", "vehicle", "straight")
    env.reset(seed=0, options={"start_state": StartState(6.0, -4.0, 1.3, 0.5, 35.0, 0.1)})
    sim, g = env.env.sim, env.env.config.geometry
    crossed_at = None
    for _ in range(200):
        _, _, term, trunc, _ = env.step(np.array([-5.0]))  # the vehicle brakes and stays away
        if crossed_at is None and sim.ped.y[0] >= 0.0:
            crossed_at = float(sim.ped.x[0])
        if term or trunc or sim.ped.done[0]:
            break
    assert sim.ped.done[0] and not sim.collided[0]
    assert crossed_at is not None and abs(crossed_at) <= g.crossing_width / 2


def test_any_joint_policy_is_a_partner_and_a_bad_one_is_refused() -> None:
    env = single_agent("VC", "vehicle", RandomPolicy("VC", seed=0))
    env.reset(seed=0)
    env.step(env.action_space.sample())
    with pytest.raises(ValueError, match="variant NC, not VC"):
        single_agent("VC", "vehicle", ConstantPolicy("NC"))
    with pytest.raises(ValueError, match="dt = 0.2 s"):
        single_agent("NC", "vehicle", ConstantPolicy("NC", dt=0.2), config=SimConfig())
    with pytest.raises(TypeError, match="JointPolicy"):
        single_agent("NC", "vehicle", object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown scripted partner 'idn'.*idm"):
        single_agent("NC", "pedestrian", "idn")
    with pytest.raises(ValueError, match="agent must be one of"):
        single_agent("NC", "driver")
