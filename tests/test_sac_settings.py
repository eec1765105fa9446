"""TrainConfig's SAC settings reach SB3's SAC as what they mean, not just as numbers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pedmujoco.envs.env import PED
from pedmujoco.sim.batch import SimConfig
from training.runfolder.agents import agent_spaces, make_model
from training.settings.config import TrainConfig


@pytest.mark.parametrize("tau", [TrainConfig().tau, 0.3])  # 0.3: not SB3's default either
def test_target_critics_move_tau_of_the_way_per_gradient_step(tau: float) -> None:
    """One gradient step: target' = (1 - tau) target + tau critic' for every weight (SB3's
    Polyak update, with tau from TrainConfig)."""
    cfg = TrainConfig(tau=tau, buffer_size=1000, batch_size=32)
    obs_space, act_space = agent_spaces(cfg, SimConfig())[PED]
    m = make_model(cfg, obs_space, act_space, seed=0)
    g = np.random.default_rng(0)
    for _ in range(64):
        m.replay_buffer.add(obs_space.sample()[None], obs_space.sample()[None], act_space.sample()[None],
                            np.array([g.normal()]), np.array([False]), [{}])
    with torch.no_grad():  # start the targets away from the critics so the mix is visible
        for p in m.critic_target.parameters():
            p.add_(1.0)
    target0 = [p.detach().clone() for p in m.critic_target.parameters()]
    m.train(gradient_steps=1, batch_size=32)
    for t0, t1, c1 in zip(target0, m.critic_target.parameters(), m.critic.parameters(), strict=True):
        torch.testing.assert_close(t1, (1 - tau) * t0 + tau * c1, rtol=0, atol=1e-6)
        assert not torch.allclose(t1, t0)  # it moved
