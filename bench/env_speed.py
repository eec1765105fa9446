"""Joint environment steps per second, random actions, one process (issue 2 benchmark).

Two figures per variant:
- ``CrossingEnv``: the PettingZoo dict API, one episode at a time (N = 1);
- ``BatchSim x N``: the same core stepping N episodes in lockstep (what training
  and evaluation use), counted in joint environment steps (episodes x steps);
- the same with context (issue 31): ``SimConfig(context_k=K)`` and, per episode, a synthetic
  context of ``--context-tracks`` replayed road users (``synthetic_context``: pedestrians
  crossing ahead of the vehicle and walking along the pavements, leading traffic and parked
  cars), and the ratio of the two (the target: at most 2x slower).

    python bench/env_speed.py [--steps 20000] [--batch 64] [--repeats 3] [--context-k 8]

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
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.context import context_noise_count
from pedmujoco.world.context import KIND_PED, KIND_VEH, ContextReplay
from pedmujoco.world.start_states import EmbeddedStartSampler

_WALK = 1.3  # m/s, a synthetic context pedestrian's speed across the road
_TRAFFIC = 14.0  # m/s, leading traffic's speed towards -x


def synthetic_context(rng: np.random.Generator, m: int, cfg: SimConfig) -> ContextReplay:
    """``m`` tracks over the episode's grid, none in the vehicle's path before its goal (so that
    the context changes the work per step, not how long the random episodes last): half
    pedestrians, a third of them crossing the road (y -3 -> +3 m) 10-40 m past the zebra (ahead
    of the vehicle in its lane, listed), the rest walking along a pavement (y = -3 or +3 m),
    each from a random step until the end of its walk; half vehicles, leading traffic in the
    lane 30-60 m downstream and parked cars on the near pavement."""
    t = cfg.max_steps + 1
    steps = np.arange(t)
    n_ped = m // 2
    pos, vel, valid = np.zeros((t, m, 2)), np.zeros((t, m, 2)), np.zeros((t, m), dtype=bool)
    for j in range(m):
        start = rng.integers(0, t // 2)
        walked = _WALK * cfg.dt * (steps - start)  # m
        if j < n_ped and j % 3 == 0:  # crossing past the zebra
            pos[:, j, 0], pos[:, j, 1], vel[:, j, 1] = rng.uniform(-40.0, -10.0), -3.0 + walked, _WALK
            valid[:, j] = (steps >= start) & (walked <= 6.0)
        elif j < n_ped:  # along a pavement, either way
            sign = rng.choice([-1.0, 1.0])
            pos[:, j, 0], pos[:, j, 1], vel[:, j, 0] = rng.uniform(-30.0, 30.0) + sign * walked, \
                rng.choice([-3.0, 3.0]), sign * _WALK
            valid[:, j] = (steps >= start) & (walked <= 20.0)
        elif j % 2:  # leading traffic
            pos[:, j, 0] = rng.uniform(-60.0, -30.0) - _TRAFFIC * cfg.dt * steps
            vel[:, j, 0] = -_TRAFFIC
            valid[:, j] = True
        else:  # parked
            pos[:, j, 0], pos[:, j, 1] = rng.uniform(-40.0, 40.0), -4.0
            valid[:, j] = True
    kind = np.where(np.arange(m) < n_ped, KIND_PED, KIND_VEH)
    heading = np.broadcast_to(np.where(kind == KIND_VEH, np.pi, 0.0), (t, m))
    return ContextReplay.make(kind, pos, cfg.dt, valid, vel, heading)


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


def batch_rate(variant: str, n_steps: int, n_envs: int, context_k: int = 0, context_tracks: int = 0) -> float:
    v = get_variant(variant)
    cfg = SimConfig(context_k=context_k)
    sim = BatchSim(n_envs, v, cfg)
    sampler = EmbeddedStartSampler()
    rngs = [np.random.default_rng(i) for i in range(n_envs)]
    # A pool of contexts made before the clock starts (making them is the data layer's cost).
    pool = [synthetic_context(np.random.default_rng(100 + j), context_tracks, cfg) for j in range(16)] \
        if context_k else [None]

    def reset(i: int) -> None:
        ctx = pool[i % len(pool)]
        d = draw_episode(rngs[i], sampler, sim.cfg.max_steps, n_context_peds=context_noise_count(v, ctx))
        sim.reset_one(i, d, ctx)

    for i in range(n_envs):
        reset(i)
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
            reset(i)
    return done / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--variants", default="NC,MC,VC,VMC")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--context-k", type=int, default=8, help="K of the context case (0: no context case)")
    ap.add_argument("--context-tracks", type=int, default=36, help="synthetic context tracks per episode")
    args = ap.parse_args()
    r = range(args.repeats)
    ctx = f"with context K={args.context_k}, {args.context_tracks} tracks"
    print(f"{'variant':<8}{'CrossingEnv steps/s':>22}{'(median)':>10}{f'BatchSim x{args.batch} steps/s':>26}"
          + (f"{ctx:>40}{'ratio':>8}" if args.context_k else ""))
    for v in args.variants.split(","):
        single = [env_rate(v, args.steps) for _ in r]
        # Without and with context in turns, so that a neighbour's load hits both alike.
        batched, with_ctx, n = [], [], 5 * args.steps
        for _ in r:
            batched.append(batch_rate(v, n, args.batch))
            if args.context_k:
                with_ctx.append(batch_rate(v, n, args.batch, args.context_k, args.context_tracks))
        line = f"{v:<8}{max(single):>22.0f}{statistics.median(single):>10.0f}{max(batched):>26.0f}"
        if args.context_k:
            line += f"{max(with_ctx):>40.0f}{max(batched) / max(with_ctx):>8.2f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()
