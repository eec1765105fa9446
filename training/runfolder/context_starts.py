"""Where a training episode of a run with context starts: a data segment with its context
replayed, or the data's start-state KDE on an empty road (issue 31, docs/training.md
"Training with context").

Why its own module: the trainer's episodes and its evaluation episodes start the same way,
and the choice must come from the episode's own generator in a fixed order that a run
without context never reaches. The order, per episode generator ``rng``:

1. runs without context (``context_k`` 0): ``draw_episode(rng, sampler, n_steps)``, the draws
   of before, nothing else;
2. runs with context: ``u = rng.random()``; ``u < share`` starts from a data segment;
3. a segment start: ``k = rng.integers(len(segments))``, the segment (uniform over the 2 s
   segment starts of every pair the KDE could sample, ``keep``: not those with the
   pedestrian already past the lane centre or outside the action ranges), then
   ``draw_episode(rng, sampler, n_steps, start=segment's start, n_context_peds=...)``, whose
   context noise comes last as ever; a KDE start: ``draw_episode(rng, sampler, n_steps)``,
   unless the run puts a pedestrian in the lane of some of them (``obstacles > 0``, only then
   drawn): ``rng.random() < obstacles`` gives the KDE start one
   (``training.runfolder.lane_obstacle``, its draws next), then ``draw_episode(rng, sampler,
   n_steps, n_context_peds=...)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from data.canonical.load import InteractionSet
from data.derived.segment_context import segment_replay
from data.derived.splits import segments
from data.derived.start_extent import SEGMENT_S
from pedmujoco.sim.config import EpisodeDraws, draw_episode
from pedmujoco.sim.context import context_noise_count
from pedmujoco.task.variants import Variant
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.start_states import StartSampler, StartState
from training.runfolder.lane_obstacle import lane_obstacle


class ContextStarts:
    """The data segments a run with context starts episodes from, and the share that does.

    Replays are made on first use and kept (a DUT segment's replay of 61 steps and ~60
    tracks is about 150 kB; the 267 segments of DUT's 89 pairs at most 40 MB)."""

    def __init__(self, data: InteractionSet, share: float, dt: float, n_steps: int,
                 keep: Callable[[StartState], bool] | None = None, obstacles: float = 0.0) -> None:
        self.share = float(share)
        self.obstacles = float(obstacles)  # the share of KDE starts with a pedestrian in the lane
        self.geometry = data.site
        self.dt, self.n_steps = float(dt), int(n_steps)
        every = segments(data, SEGMENT_S)
        self.segments = [s for s in every if keep is None or keep(s.start_state())]
        self.dropped = len(every) - len(self.segments)  # starts the KDE never samples either
        if not self.segments:
            raise ValueError(f"none of the {len(every)} segment starts is a start state training samples")
        self._pairs = {p.pair_id: p for p in data.pairs}
        self._replays: dict[int, ContextReplay] = {}

    def __len__(self) -> int:
        return len(self.segments)

    def replay(self, k: int) -> ContextReplay:
        """Segment ``k``'s context from its first sample to its pair's end."""
        if k not in self._replays:
            s = self.segments[k]
            self._replays[k] = segment_replay(self._pairs[s.pair_id], s.start, self.dt, self.n_steps)
        return self._replays[k]


def episode_start(rng: np.random.Generator, sampler: StartSampler, variant: Variant, n_steps: int,
                  context: ContextStarts | None) -> tuple[EpisodeDraws, ContextReplay | None]:
    """One episode's draws and context (None: an empty road), in the module doc's order."""
    if context is None:
        return draw_episode(rng, sampler, n_steps), None
    if not rng.random() < context.share:
        if not (context.obstacles and rng.random() < context.obstacles):
            return draw_episode(rng, sampler, n_steps), None
        crowd = lane_obstacle(rng, context.dt, context.n_steps, context.geometry)
        return draw_episode(rng, sampler, n_steps, n_context_peds=context_noise_count(variant, crowd)), crowd
    k = int(rng.integers(len(context)))
    replay = context.replay(k)
    return draw_episode(rng, sampler, n_steps, start=context.segments[k].start_state(),
                        n_context_peds=context_noise_count(variant, replay)), replay
