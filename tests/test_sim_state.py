"""BatchSim.state_dict()/load_state_dict(): a checkpoint restores the exact episodes."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.envs.policy import RandomPolicy
from pedmujoco.sim.batch import BatchSim, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler


def _stepped(variant: str, n: int = 4, steps: int = 15) -> BatchSim:
    sim = BatchSim(n, get_variant(variant))
    for i in range(n):
        sim.reset_one(i, draw_episode(np.random.default_rng(i), EmbeddedStartSampler(), sim.cfg.max_steps))
    pol = RandomPolicy(variant, seed=3)
    for _ in range(steps):
        sim.step(*pol.act(*sim.observe()))
    return sim


@pytest.mark.parametrize("variant", ["VC_noise", "VMC"])
def test_a_loaded_state_continues_exactly_like_the_original(variant: str) -> None:
    sim = _stepped(variant)
    state = sim.state_dict()
    twin = BatchSim(sim.n, get_variant(variant))
    twin.load_state_dict(state)
    pa, pb = RandomPolicy(variant, seed=9), RandomPolicy(variant, seed=9)
    for _ in range(20):
        ia, ib = sim.step(*pa.act(*sim.observe())), twin.step(*pb.act(*twin.observe()))
        np.testing.assert_array_equal(ia.ped_reward, ib.ped_reward)
    for a, b in zip(sim.observe(), twin.observe(), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sim.belief.pos_var, twin.belief.pos_var)


def test_the_snapshot_does_not_change_when_the_sim_steps_on() -> None:
    sim = _stepped("VMC")
    state = sim.state_dict()
    x = state["arrays"]["ped_x"].copy()  # type: ignore[index]
    sim.step(*RandomPolicy("VMC", seed=1).act(*sim.observe()))
    np.testing.assert_array_equal(state["arrays"]["ped_x"], x)  # type: ignore[index]


def test_a_state_of_another_version_size_or_variant_is_refused() -> None:
    state = _stepped("VMC").state_dict()
    with pytest.raises(ValueError, match="version"):
        BatchSim(4, get_variant("VMC")).load_state_dict({**state, "version": 0})
    with pytest.raises(ValueError, match="4 VMC episodes, this sim has 2 VMC"):
        BatchSim(2, get_variant("VMC")).load_state_dict(state)
    bad = {**state, "arrays": {**state["arrays"], "ped_x": np.zeros(3)}}  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="'ped_x' has shape"):
        BatchSim(4, get_variant("VMC")).load_state_dict(bad)
