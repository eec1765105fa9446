"""The draws of many episodes with given start states, from their seeds, without a generator each call.

Why: a fitting objective rolls out the same 1,335 episodes (same seeds, same start
states) at every Bayesian-optimisation point; only the population differs. With a
population and a start state given, every number ``draw_episode`` takes from an
episode's generator is a standard normal (``Generator.normal(mu, sd)`` is
``mu + sd * standard_normal()``, bit for bit), so the first normals of each seed's
stream are drawn once here, and each call maps them through the population,
vectorised over episodes, with the same rejection rule for values below a floor.
Bit-identical to ``draw_episode`` (tests/test_draw_streams.py); an episode that would
need more redraws than the stream holds is drawn by ``draw_episode`` itself.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pedmujoco.humans.params import EXTRA_PARAM_NAMES, PARAM_FLOORS, PARAM_NAMES, Population
from pedmujoco.sim.config import EpisodeDraws, draw_episode
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

REDRAWS = 20  # Population.draw_individual's redraws of a value below its floor
SLACK = 8  # normals kept per episode beyond the ones used without any redraw


class EpisodeStreams:
    """The first standard normals of each episode seed's generator (``np.random.default_rng(seed)``)."""

    def __init__(self, seeds: Sequence[int] | np.ndarray, n_steps: int) -> None:
        self.seeds = np.asarray(seeds, dtype=np.int64)
        self.n_steps = int(n_steps)
        self.n_normals = len(PARAM_NAMES) + 6 + 3 * (self.n_steps + 1) + len(EXTRA_PARAM_NAMES) + SLACK
        self.z = np.empty((len(self.seeds), self.n_normals))
        for i, s in enumerate(self.seeds.tolist()):
            self.z[i] = np.random.default_rng(int(s)).standard_normal(self.n_normals)

    def draws(self, population: Population, starts: Sequence[StartState]) -> list[EpisodeDraws]:
        """``[draw_episode(default_rng(seed), _, n_steps, population, start) ...]``, bit for bit."""
        m = len(self.seeds)
        if len(starts) != m:
            raise ValueError(f"EpisodeStreams.draws: {len(starts)} start states for {m} seeds")
        rows = np.arange(m)
        pos = np.zeros(m, dtype=np.int64)
        last = self.n_normals - 1
        overflow = np.zeros(m, dtype=bool)
        everyone = np.ones(m, dtype=bool)

        def take(mask: np.ndarray) -> np.ndarray:
            """The next normal of the episodes in ``mask`` (the stream's end: drawn directly)."""
            r = rows[mask]
            overflow[r[pos[r] > last]] = True
            return self.z[r, np.minimum(pos[r], last)]

        def individual(params: Sequence[str]) -> dict[str, np.ndarray]:
            out = {}
            for p in params:
                mu, sd, floor = float(population.mu[p]), float(population.sigma[p]), PARAM_FLOORS[p]
                v = mu + sd * take(everyone)
                pos[:] += 1
                for _ in range(REDRAWS):
                    low = v < floor
                    if not low.any():
                        break
                    v[low] = mu + sd * take(low)
                    pos[low] += 1
                out[p] = np.maximum(v, floor)
            return out

        paper = individual(PARAM_NAMES)
        overflow[pos + 6 + 3 * (self.n_steps + 1) > self.n_normals] = True
        belief = self.z[rows[:, None], np.minimum(pos[:, None] + np.arange(6), last)]
        pos += 6
        k = 3 * (self.n_steps + 1)
        noise = self.z[rows[:, None], np.minimum(pos[:, None] + np.arange(k), last)]
        noise = noise.reshape(m, self.n_steps + 1, 3)
        pos += k
        extra = individual(EXTRA_PARAM_NAMES)
        values = {**paper, **extra}
        sampler = EmbeddedStartSampler()  # unused: every start is given
        out = []
        for i in range(m):
            if overflow[i]:
                out.append(draw_episode(np.random.default_rng(int(self.seeds[i])), sampler, self.n_steps,
                                        population=population, start=starts[i]))
                continue
            out.append(EpisodeDraws(population, {p: float(v[i]) for p, v in values.items()}, starts[i],
                                    belief[i], noise[i]))
        return out
