"""Each learner's own random stream: SB3's (torch, numpy) global state, swapped per learner.

Why: SB3 draws its minibatches from numpy's global generator and
its actions from torch's. Shared by two learners in one process, the draws of one
depend on the other's, so moving a learner to another process would change both. With
``learner_rng = "own"`` each learner has its own (torch, numpy) state, swapped in for its
``train()`` and out after it, and the trainer's own draws (the stochastic actions)
keep the process's global state: results are the same bit for bit whether the learners
share a process or not (tests/test_learners.py). ``"shared"`` is the behaviour of runs
made before (both learners and the acting on the process's global state, in that order).
Covers the CPU generators; on a GPU, CUDA's generator stays shared.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

RngState = tuple[torch.Tensor, Any]
"""(torch.get_rng_state(), np.random.get_state()): one learner's random stream."""


def global_rng() -> RngState:
    return torch.get_rng_state(), np.random.get_state()  # noqa: NPY002 - SB3 samples from it


def set_global_rng(st: RngState) -> None:
    torch.set_rng_state(st[0])
    np.random.set_state(st[1])  # noqa: NPY002 - SB3 samples from it


def learner_stream(seed: int, agent_index: int) -> RngState:
    """A learner's own stream, from the run's seed and the agent; the global state is left as it was."""
    ss = np.random.SeedSequence([seed, 3, agent_index])
    saved = global_rng()
    torch.manual_seed(int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))
    np.random.seed(ss.generate_state(4))  # noqa: NPY002 - the legacy generator SB3 uses
    st = global_rng()
    set_global_rng(saved)
    return st
