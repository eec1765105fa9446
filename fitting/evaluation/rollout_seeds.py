"""The random numbers of a rollout: episode seeds, their episode streams, the policy's sampling.

Why a module of its own: a fit calls the evaluator at every candidate population, and
the comparison is fair only under common random numbers. So the episode seeds derive
from one seed alone, the draws of those seeds (``EpisodeStreams``: the first normals
of each seed's stream) are drawn once and kept for the next calls, and a stochastic
policy samples from a torch stream seeded from the same seed and restored afterwards.
Everything here is about repeatability and the caller's global state, nothing about
what is simulated (:mod:`fitting.evaluation.rollout`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from pedmujoco.sim.draw_streams import EpisodeStreams

_STREAMS: OrderedDict[tuple[bytes, int], EpisodeStreams] = OrderedDict()
_STREAMS_KEPT = 4  # objectives in use at once (a fit's, a fold's validation, ...): ~1 MB each


def episode_streams(seeds: np.ndarray, n_steps: int) -> EpisodeStreams:
    """The episode streams of these seeds, drawn once and kept for the next calls."""
    key = (seeds.tobytes(), int(n_steps))
    if key in _STREAMS:
        _STREAMS.move_to_end(key)
        return _STREAMS[key]
    st = _STREAMS[key] = EpisodeStreams(seeds, n_steps)
    while len(_STREAMS) > _STREAMS_KEPT:
        _STREAMS.popitem(last=False)
    return st


def episode_seeds(seed: int, n: int) -> np.ndarray:
    """``n`` independent 32-bit episode seeds derived from one seed."""
    return np.random.SeedSequence(seed).generate_state(n).astype(np.int64)


@contextmanager
def seeded_policy_sampling(seed: int) -> Iterator[None]:
    """SB3 samples stochastic actions from torch's global generator. Fork it, seed the
    fork from the rollout's seed, and restore the caller's state afterwards, so that a
    stochastic evaluation is repeatable and leaves no trace in global state.

    Also one torch thread meanwhile (the caller's count restored): the actors' matrices
    are small (episodes x 64), and on 2 loaded cores torch's 2 intra-op threads spun in
    them; one fitting objective on the 89 DUT pairs took 4.0 s instead of 0.35 s
    (docs/fitting.md "Speed")."""
    import torch  # deferred: ~1 s to import, and only SB3 (stochastic) policies need it

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            yield
    finally:
        torch.set_num_threads(threads)
