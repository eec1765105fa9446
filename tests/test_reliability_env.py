"""Issue 12, item 8: ``CrossingEnv.reset`` refuses a bad start state or seed, naming
the field, and stepping before the first reset says what happened."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.world.start_states import StartState

GOOD = StartState(0.0, -4.0, 1.2, 0.0, 25.0, 8.0)


@pytest.fixture(scope="module")
def env() -> CrossingEnv:
    return CrossingEnv("VMC")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("ped_x", math.nan, "must be finite"),
        ("veh_speed", math.inf, "must be finite"),
        ("ped_heading", math.nan, "must be finite"),
        ("veh_speed", -3.0, "outside"),
        ("ped_speed", -0.1, "outside"),
        ("veh_x", 1e9, "outside"),
        ("ped_y", -1e9, "outside"),
        ("veh_accel", 50.0, "outside"),
        ("ped_x", "abc", "must be a number"),
        ("veh_x", True, "must be a number"),
    ],
)
def test_bad_start_state_names_the_field(env: CrossingEnv, field: str, value: object,
                                          message: str) -> None:
    bad = GOOD._replace(**{field: value})
    with pytest.raises(ValueError, match=rf"start_state\.{field}.*{message}|"
                                         rf"start_state\.{field} = .* {message}"):
        env.reset(seed=0, options={"start_state": bad})


def test_a_plausible_start_state_is_kept_as_given(env: CrossingEnv) -> None:
    # a real DUT pedestrian: 13 m behind the kerb, running at 3.1 m/s
    st = StartState(-2.0, -13.3, 3.1, 0.2, 13.4, 1.9, -0.1)
    env.reset(seed=0, options={"start_state": st})
    s = env.state()
    assert (s[0], s[1], s[5], s[7]) == pytest.approx((-2.0, -13.3, 13.4, 1.9))
    obs, *_ = env.step({PED: np.array([1.0, 0.0, 0.0]), VEH: np.array([0.0])})
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_start_state_as_mapping_or_sequence(env: CrossingEnv) -> None:
    env.reset(seed=0, options={"start_state": GOOD._asdict()})
    assert env.state()[5] == pytest.approx(25.0)
    env.reset(seed=0, options={"start_state": tuple(GOOD)})
    assert env.state()[5] == pytest.approx(25.0)
    with pytest.raises(ValueError, match="reset option 'start_state'"):
        env.reset(seed=0, options={"start_state": 3.0})
    with pytest.raises(ValueError, match="reset option 'start_state'"):
        env.reset(seed=0, options={"start_state": {"ped_x": 0.0, "speed": 1.0}})


@pytest.mark.parametrize("seed", [-1, 1.5, "abc", True, [1, 2]])
def test_bad_seed_names_seed(env: CrossingEnv, seed: object) -> None:
    with pytest.raises(ValueError, match=r"reset\(seed=\.\.\.\) must be an integer >= 0"):
        env.reset(seed=seed)  # type: ignore[arg-type]


def test_numpy_integer_seed_is_the_same_episode_as_int() -> None:
    a, b = CrossingEnv("VMC"), CrossingEnv("VMC")
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=np.int64(7))  # type: ignore[arg-type]
    np.testing.assert_array_equal(oa[PED], ob[PED])


def test_step_before_reset_says_so() -> None:
    fresh = CrossingEnv("NC")
    with pytest.raises(RuntimeError, match="before the first reset"):
        fresh.step({PED: np.array([1.0, 0.0]), VEH: np.array([0.0])})
