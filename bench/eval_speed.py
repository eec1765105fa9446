"""Speed of the batched evaluator against a plain loop over single CrossingEnv episodes.

    .venv/bin/python -m data.extract --source dut --out /tmp/dut.csv
    .venv/bin/python bench/eval_speed.py --data /tmp/dut.csv [--run RUN_DIR] [--pairs 34]

Targets (issue 5, on these 2 cores):
- one fitting objective (5 rollouts x all pairs x three 2 s segments, scored): <= 1 s
  (issue 16: <= 0.15 s on the 89 DUT pairs; printed beside the evaluator before issue 16,
  which reset each episode with ``BatchSim.reset_one``);
- a full-length evaluation (5 rollouts x all pairs, scored): <= 2 s.

The policy is a trained run (``--run``) or, by default, a stand-in with the cost of one:
two torch MLPs of the SAC size [256, 128, 64] with random weights. ``--pairs N``
repeats the data's pairs up to N (the paper had 34) to show how the time scales.
Prints figures; asserts nothing (timings belong in benchmarks, not tests).
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from collections.abc import Callable, Iterator

import numpy as np
import torch

from data.canonical.load import load_set, make_set
from data.derived.pair_sim import sim_config_for
from fitting.evaluation.objective import Objective
from fitting.evaluation.rollout import full_segments, rollout, split_segments
from fitting.measures.features import FEATURES, compute_features
from fitting.measures.metrics import RealReference, composite, displacement_errors, feature_nll
from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.humans.params import Population
from pedmujoco.task.variants import get_variant


class MLPStandIn:
    """JointPolicy with the inference cost of the SAC actors (random weights)."""

    def __init__(self, variant: str, hidden: tuple[int, ...] = (256, 128, 64)) -> None:
        self.variant = get_variant(variant)
        self.dt = 0.1
        env = CrossingEnv(self.variant)
        torch.manual_seed(0)
        self.nets, self.lo, self.hi = {}, {}, {}
        for a in (PED, VEH):
            k, sp = env.observation_space(a).shape[0], env.action_space(a)
            layers: list[torch.nn.Module] = []
            n_in = k
            for h in hidden:
                layers += [torch.nn.Linear(n_in, h), torch.nn.ReLU()]
                n_in = h
            layers += [torch.nn.Linear(n_in, sp.shape[0]), torch.nn.Tanh()]
            self.nets[a] = torch.nn.Sequential(*layers)
            self.lo[a], self.hi[a] = sp.low.astype(float), sp.high.astype(float)

    def _one(self, a: str, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            z = self.nets[a](torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()
        return self.lo[a] + 0.5 * (z + 1.0) * (self.hi[a] - self.lo[a])

    def act(self, obs_ped, obs_veh, deterministic=True):
        return self._one(PED, obs_ped), self._one(VEH, obs_veh)


def _median_time(fn: Callable[[], object], n: int, clock: Callable[[], float] = time.perf_counter) -> float:
    ts = []
    for _ in range(n):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return statistics.median(ts)


def plain_loop(policy, variant, pop, segments, repeats, seed, cfg) -> list[np.ndarray]:
    """The reference: one CrossingEnv episode after another, batch-1 inference."""
    from fitting.evaluation.rollout_seeds import episode_seeds

    seeds = episode_seeds(seed, len(segments) * repeats)
    env = CrossingEnv(variant, config=cfg, population=pop)
    out = []
    for m, s in enumerate(np.repeat(np.arange(len(segments)), repeats)):
        seg = segments[s]
        obs, _ = env.reset(seed=int(seeds[m]), options={"start_state": seg.start_state(), "population": pop})
        states = [env.state()]
        for _ in range(seg.n_steps):
            if not env.agents:
                states.append(states[-1])
                continue
            a_ped, a_veh = policy.act(obs[PED][None], obs[VEH][None], False)
            acts = {PED: a_ped[0], VEH: a_veh[0]}
            new, *_ = env.step({a: acts[a] for a in env.agents})
            obs = {**obs, **new}
            states.append(env.state())
        out.append(np.array(states))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--run", default=None, help="a SAC run folder (default: the MLP stand-in)")
    ap.add_argument("--variant", default="VMC")
    ap.add_argument("--pairs", type=int, default=0, help="repeat the pairs up to this many (0: as is)")
    ap.add_argument("--calls", type=int, default=5, help="timed calls (median reported)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    data = load_set(a.data)
    if a.pairs and a.pairs > len(data):
        pairs = [data.pairs[i % len(data)] for i in range(a.pairs)]
        data = make_set(pairs, data.source, data.dt, data.site)
    if a.run:
        from training.loader import load_run

        policy = load_run(a.run, variant=a.variant)
    else:
        policy = MLPStandIn(a.variant)
    pop = Population.midpoint()
    print(f"data: {a.data}, {len(data)} pairs, dt {data.dt} s, variant {a.variant}, "
          f"policy {'run ' + a.run if a.run else 'MLP stand-in [256,128,64]'}, torch threads 1")

    # --- fitting objective: 5 rollouts x pairs x 2 s segments, composite NLL
    obj = Objective(policy, data, repeats=5, seed=0)
    obj(pop)  # warm-up (first torch call, caches)
    t_obj = _median_time(lambda: obj(pop), a.calls)
    n_ep = len(obj.segments) * 5
    print(f"objective: {len(obj.segments)} segments x 5 = {n_ep} episodes of "
          f"{obj.segments[0].n_steps} steps: batched {t_obj:.3f} s per call (target <= 1 s)")
    cfg = obj.config
    c_obj = _median_time(lambda: obj(pop), a.calls, clock=time.process_time)
    with _before_issue_16():
        obj(pop)
        t_old = _median_time(lambda: obj(pop), a.calls)
        c_old = _median_time(lambda: obj(pop), a.calls, clock=time.process_time)
        old_value = obj(pop)
    assert old_value == obj(pop), "the batched reset must not change the objective"
    # CPU time: the process is single-threaded, so on a shared machine it is what the
    # wall-clock would be on an idle one.
    print(f"objective before issue 16 (reset_one per episode, masked groups): {t_old:.3f} s wall, "
          f"{c_old:.3f} s CPU; now {t_obj:.3f} s wall, {c_obj:.3f} s CPU ({c_old / c_obj:.1f}x less CPU, "
          f"same value {old_value:.6f}; target <= 0.15 s)")

    def plain_objective() -> float:
        st = plain_loop(policy, a.variant, pop, obj.segments, 5, 0, cfg)
        return _score_plain(st, obj)

    t_plain = _median_time(plain_objective, 1)
    print(f"objective, plain loop over single CrossingEnv episodes: {t_plain:.3f} s "
          f"({t_plain / t_obj:.1f}x slower)")

    # --- full-length evaluation: 5 rollouts x pairs, scored (NLL, ADE, FDE)
    segs = full_segments(data)
    from fitting.measures.features import states_from_pairs

    real = states_from_pairs(segs)
    ref = RealReference.fit(compute_features(real))

    def full_eval() -> float:
        r = rollout(policy, a.variant, pop, segs, 5, 0, data=data)
        nll = composite(feature_nll(ref, compute_features(r.states), r.segment, len(segs)))
        displacement_errors(r.states, real, r.segment)
        return nll

    full_eval()
    t_full = _median_time(full_eval, a.calls)
    print(f"full-length evaluation: {len(segs)} pairs x 5 = {len(segs) * 5} episodes of "
          f"{max(s.n_steps for s in segs)} steps: batched {t_full:.3f} s (target <= 2 s)")
    cfg_full = sim_config_for(data, data.dt, max(s.n_steps for s in segs))
    t0 = time.perf_counter()
    plain_loop(policy, a.variant, pop, segs, 5, 0, cfg_full)
    t_full_plain = time.perf_counter() - t0
    print(f"full-length, plain loop: {t_full_plain:.3f} s ({t_full_plain / t_full:.1f}x slower)")
    print(f"segments per pair: {len(split_segments(data)) / len(data):.1f}; features: {len(FEATURES)}")


@contextlib.contextmanager
def _before_issue_16() -> Iterator[None]:
    """The evaluator as it was: every episode reset by ``BatchSim.reset_one``, and the
    per-segment scores by boolean masks (restored on exit)."""
    import fitting.evaluation.rollout
    import fitting.measures.metrics

    def one_by_one(sim, idx, draws) -> None:  # type: ignore[no-untyped-def]
        for i, d in zip(idx, draws, strict=True):
            sim.reset_one(int(i), d)

    saved = fitting.evaluation.rollout.reset_many, fitting.measures.metrics._contiguous_groups
    fitting.evaluation.rollout.reset_many = one_by_one
    fitting.measures.metrics._contiguous_groups = lambda segment, n: None
    try:
        yield
    finally:
        fitting.evaluation.rollout.reset_many, fitting.measures.metrics._contiguous_groups = saved


def _score_plain(states: list[np.ndarray], obj: Objective) -> float:
    """Score plain-loop episodes with the same metric code (env.state() columns)."""
    from fitting.measures.features import States

    t = max(len(s) for s in states)
    arr = np.full((len(states), t, 10), np.nan)
    for i, s in enumerate(states):
        arr[i, : len(s)] = s
    length = np.array([len(s) for s in states])
    st = States(obj.config.dt, length, arr[..., 0], arr[..., 1], arr[..., 2], arr[..., 3], arr[..., 5],
                arr[..., 6], arr[..., 7])
    seg = np.repeat(np.arange(len(obj.segments)), 5)
    return composite(feature_nll(obj.reference, compute_features(st), seg, len(obj.segments)))


if __name__ == "__main__":
    main()
