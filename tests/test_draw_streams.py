"""The cached episode streams give exactly ``draw_episode``'s draws (the seeding contract)."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.humans.params import PARAM_FLOORS, Population
from pedmujoco.sim.config import draw_episode
from pedmujoco.sim.draw_streams import EpisodeStreams
from pedmujoco.world.start_states import EmbeddedStartSampler


def _reference(seeds, n_steps, pop, starts):  # type: ignore[no-untyped-def]
    return [draw_episode(np.random.default_rng(int(s)), EmbeddedStartSampler(), n_steps, population=pop,
                         start=st) for s, st in zip(seeds, starts, strict=True)]


def _same(a, b) -> None:  # type: ignore[no-untyped-def]
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.population is y.population and x.start == y.start
        assert x.individual == y.individual and list(x.individual) == list(y.individual)
        assert np.array_equal(x.belief_z, y.belief_z) and np.array_equal(x.noise_z, y.noise_z)


@pytest.mark.parametrize("pop_seed", range(4))
def test_the_streams_give_draw_episodes_draws_bit_for_bit(pop_seed: int) -> None:
    g = np.random.default_rng(pop_seed)
    seeds = g.integers(0, 2**32, 300)
    sampler = EmbeddedStartSampler()
    starts = [sampler.sample(g) for _ in seeds]
    streams = EpisodeStreams(seeds, 20)
    for _ in range(3):  # one stream, several populations (a fit's points)
        pop = Population.sample(g)
        _same(streams.draws(pop, starts), _reference(seeds, 20, pop, starts))


def test_values_below_a_floor_are_redrawn_as_draw_episode_does() -> None:
    """A population centred at the floor: about half of the first values are redrawn, some
    several times; one far below it needs more redraws than the stream keeps (drawn directly)."""
    seeds = np.arange(400)
    starts = [EmbeddedStartSampler().sample(np.random.default_rng(1))] * len(seeds)
    base = Population.midpoint()
    at_floor = Population(mu={**base.mu, "w_veh": PARAM_FLOORS["w_veh"]}, sigma={**base.sigma, "w_veh": 0.5})
    _same(EpisodeStreams(seeds, 12).draws(at_floor, starts), _reference(seeds, 12, at_floor, starts))
    far = Population(mu={**base.mu, "w_veh": -3.0}, sigma={**base.sigma, "w_veh": 1.0})
    drawn = EpisodeStreams(seeds, 12).draws(far, starts)
    _same(drawn, _reference(seeds, 12, far, starts))
    assert sum(d.individual["w_veh"] == PARAM_FLOORS["w_veh"] for d in drawn) > 0  # clipped after 20
