"""Joint environment steps per second, random actions, one process (issue 2 benchmark).

Two figures per variant:
- ``CrossingEnv``: the PettingZoo dict API, one episode at a time (N = 1);
- ``BatchSim x N``: the same core stepping N episodes in lockstep (what training
  and evaluation use), counted in joint environment steps (episodes x steps).

    python bench/env_speed.py [--steps 20000] [--batch 64] [--repeats 3]

Each figure is the best of ``--repeats`` runs (as ``timeit`` reports): on a shared
2-core machine the slower runs measure the neighbours, not the code. The median of
the single-episode runs is printed too, for the spread.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from pedmujoco import CrossingEnv, get_variant
from pedmujoco.sim.batch import BatchSim, draw_episode
from pedmujoco.world.start_states import EmbeddedStartSampler


def env_rate(variant: str, n_steps: int) -> float:
    env = CrossingEnv(variant)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    lo = {a: env.action_space(a).low for a in env.possible_agents}
    hi = {a: env.action_space(a).high for a in env.possible_agents}
    acts = {a: rng.uniform(lo[a], hi[a], size=(n_steps, len(lo[a]))) for a in env.possible_agents}
    t0 = time.perf_counter()
    for i in range(n_steps):
        env.step({a: acts[a][i] for a in env.agents})
        if not env.agents:
            env.reset()
    return n_steps / (time.perf_counter() - t0)


def batch_rate(variant: str, n_steps: int, n_envs: int) -> float:
    v = get_variant(variant)
    sim = BatchSim(n_envs, v)
    sampler = EmbeddedStartSampler()
    rngs = [np.random.default_rng(i) for i in range(n_envs)]
    for i in range(n_envs):
        sim.reset_one(i, draw_episode(rngs[i], sampler, sim.cfg.max_steps))
    env = CrossingEnv(v)
    lo_p, hi_p = env.action_space("pedestrian").low, env.action_space("pedestrian").high
    rng = np.random.default_rng(2)
    done = 0
    t0 = time.perf_counter()
    while done < n_steps:
        ap = rng.uniform(lo_p, hi_p, size=(n_envs, len(lo_p)))
        av = rng.uniform(-5.0, 3.0, size=(n_envs, 1))
        sim.step(ap, av)
        sim.observe()
        done += n_envs
        for i in np.flatnonzero(sim.ended):
            sim.reset_one(i, draw_episode(rngs[i], sampler, sim.cfg.max_steps))
    return done / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--variants", default="NC,MC,VC,VMC")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    r = range(args.repeats)
    print(f"{'variant':<8}{'CrossingEnv steps/s':>22}{'(median)':>10}{f'BatchSim x{args.batch} steps/s':>26}")
    for v in args.variants.split(","):
        single = [env_rate(v, args.steps) for _ in r]
        batched = max(batch_rate(v, 5 * args.steps, args.batch) for _ in r)
        print(f"{v:<8}{max(single):>22.0f}{statistics.median(single):>10.0f}{batched:>26.0f}", flush=True)


if __name__ == "__main__":
    main()
