"""The warm-up's random actions (training.sac.warmup): drawn about a physical 0 by default,
so the driver's exploration neither brakes nor accelerates on average; the whole Box for
runs saved before the setting and for the paper preset, bit for bit as before."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState
from training.sac.warmup import draw_warmup, warmup_bounds
from training.settings.config import PRESETS, TrainConfig

CFG = SimConfig()
SPACES = action_spaces(get_variant("VMC"), CFG)


def physical(space, scaled: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """SB3's unscale_action: -1 is the Box's low end, 1 its high end."""
    low, high = space.low.astype(float), space.high.astype(float)
    return low + 0.5 * (scaled + 1.0) * (high - low)


def test_neutral_draws_the_drivers_acceleration_over_minus_3_to_3_and_leaves_the_pedestrian() -> None:
    lo, hi = warmup_bounds(SPACES[VEH], "neutral")
    assert physical(SPACES[VEH], lo) == pytest.approx([-3.0])
    assert physical(SPACES[VEH], hi) == pytest.approx([3.0])
    # speed [0, 2.5] does not span 0; heading change and gaze are symmetric already
    p_lo, p_hi = warmup_bounds(SPACES[PED], "neutral")
    assert p_lo.tolist() == [-1.0, -1.0, -1.0] and p_hi.tolist() == [1.0, 1.0, 1.0]
    b_lo, b_hi = warmup_bounds(SPACES[VEH], "box")
    assert b_lo.tolist() == [-1.0] and b_hi.tolist() == [1.0]


def test_the_neutral_warmup_does_not_brake_on_average_and_the_box_does() -> None:
    n = 20_000
    for warmup, mean in (("neutral", 0.0), ("box", -1.0)):
        bounds = warmup_bounds(SPACES[VEH], warmup)
        a = physical(SPACES[VEH], draw_warmup(np.random.default_rng(0), bounds, n))
        sd = a.std()
        assert abs(a.mean() - mean) < 4 * sd / np.sqrt(n), (warmup, a.mean())
    a = physical(SPACES[VEH], draw_warmup(np.random.default_rng(0), warmup_bounds(SPACES[VEH], "neutral"), n))
    assert a.min() >= -3.0 - 1e-9 and a.max() <= 3.0 + 1e-9


def test_the_box_warmup_is_the_draw_of_before_bit_for_bit() -> None:
    for space in SPACES.values():
        got = draw_warmup(np.random.default_rng(7), warmup_bounds(space, "box"), 16)
        assert np.array_equal(got, np.random.default_rng(7).uniform(-1.0, 1.0, (16, space.shape[0])))


def _arrivals(warmup: str, n: int = 64) -> float:
    """Share of n warm-up episodes (NC, random driver actions every step, the pedestrian far
    away and standing) whose vehicle reaches its goal from 15 m out at 3 m/s: CQUT-PVI's kind
    of start."""
    sim = BatchSim(n, get_variant("NC"), CFG)
    start = StartState(ped_x=-15.0, ped_y=-6.0, ped_speed=0.0, ped_heading=0.0, veh_x=15.0, veh_speed=3.0)
    for i in range(n):
        sim.reset_one(i, draw_episode(np.random.default_rng(i), EmbeddedStartSampler(), CFG.max_steps,
                                      start=start))
    rng, bounds = np.random.default_rng(1), warmup_bounds(SPACES[VEH], warmup)
    ped = np.zeros((n, len(sim.action_bounds.ped_low)))
    arrived = np.zeros(n, dtype=bool)
    for _ in range(CFG.max_steps):
        info = sim.step(ped, physical(SPACES[VEH], draw_warmup(rng, bounds, n)))
        arrived |= info.veh_done & ~info.truncated
        if sim.ended.all():
            break
    return float(arrived.mean())


def test_from_a_slow_near_start_neutral_warmup_episodes_arrive_and_box_ones_do_not() -> None:
    """Why the setting exists: a critic that never sees an arrival learns to stand."""
    box, neutral = _arrivals("box"), _arrivals("neutral")
    assert box <= 0.05 and neutral >= 0.3, (box, neutral)


def test_the_setting_defaults_saved_runs_and_the_paper_preset() -> None:
    assert TrainConfig().warmup == "neutral"
    assert TrainConfig.from_dict({}).warmup == "box"  # a run saved before the setting
    assert PRESETS["paper"]["warmup"] == "box"
    with pytest.raises(ValueError, match="warmup"):
        TrainConfig(warmup="gauss")
