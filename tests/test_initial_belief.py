"""The simulator's own initial-belief draw (paper, "Bayesian visual perception")."""

from __future__ import annotations

import numpy as np

from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

START = StartState(ped_x=0.5, ped_y=-3.0, ped_speed=1.3, ped_heading=0.0, veh_x=30.0, veh_speed=9.0)


def _reset_many(n: int) -> tuple[BatchSim, np.ndarray]:
    """n VMC episodes from one start state, each with its own generator; returns the sim
    and the first observation's sd (the belief's position sd by construction)."""
    sim = BatchSim(n, get_variant("VMC"))
    pop = Population.midpoint()
    for i in range(n):
        d = draw_episode(np.random.default_rng(1000 + i), EmbeddedStartSampler(), sim.cfg.max_steps,
                         population=pop, start=START)
        sim.reset_one(i, d)
    return sim, sim._observation_sd()


def test_beliefs_start_centred_on_the_truth_with_the_papers_spread() -> None:
    n = 4000
    sim, pos_sd = _reset_many(n)
    cfg = SimConfig()
    b = sim.belief
    true_pos = np.array([START.veh_x, START.ped_x, START.ped_y])
    true_vel = np.array([-START.veh_speed, 0.0, START.ped_speed])  # heading 0: walking along +y
    z_pos = (b.pos - true_pos) / pos_sd
    vel_sd = np.array([cfg.veh_speed_belief_sd, cfg.ped_speed_belief_sd, cfg.ped_speed_belief_sd])
    z_vel = (b.vel - true_vel) / vel_sd
    # Standardised errors: mean 0 (5 standard errors) and sd 1 (3 %), on every axis.
    for z in (z_pos, z_vel):
        assert np.all(np.abs(z.mean(axis=0)) < 5 / np.sqrt(n))
        np.testing.assert_allclose(z.std(axis=0), 1.0, rtol=0.03)
    # The stated variances are the ones drawn from.
    np.testing.assert_allclose(b.pos_var, pos_sd**2, rtol=1e-12)
    np.testing.assert_allclose(b.vel_var, np.broadcast_to(vel_sd**2, (n, 3)), rtol=1e-12)


def test_the_draw_is_the_episodes_own() -> None:
    a, _ = _reset_many(3)
    b, _ = _reset_many(3)
    np.testing.assert_array_equal(a.belief.x, b.belief.x)
    assert not np.allclose(a.belief.x[0], a.belief.x[1])
