"""Batched rollout evaluator: every rollout of every real pair (or 2 s segment) in lockstep.

API (stable; ``fitting/fit.py`` builds on it)
---------------------------------------------
- ``full_segments(data) -> list[Segment]``: one segment per real pair, whole length
  (the paper's evaluation).
- ``split_segments(data, seg_s=2.0) -> list[Segment]``: each pair cut into
  consecutive ``seg_s`` segments (the paper's fitting: a 6 s pair gives three 2 s
  segments); a segment starts from the real state at its first sample.
- ``rollout(policy, variant, population, segments, repeats=5, seed=0, ...) -> Rollouts``:
  simulate ``repeats`` rollouts per segment with the population fixed, all in one
  :class:`pedmujoco.sim.batch.BatchSim`, with one batched ``policy.act`` per step.
  A run with context (``context_k > 0``) replays each segment's own context road users
  (``contexts=``, or made from ``data``; ``Rollouts.context_collided``).
- ``replay(segments, repeats)``: the real data as if it were a model (ADE = FDE = 0).
- ``fitting.evaluation.objective.Objective(policy, data, repeats=5, seed=0, seg_s=2.0)``:
  ``objective(population)``
  (a Population or flat ``{"mu_nu_ped": ..}``) returns the composite NLL on the 2 s
  segments; ``objective.details(population)`` returns the per-feature scores too.
  The KDEs of the real data and the seeds are built once, so one call is one
  batched rollout plus scoring (see bench/eval_speed.py).

Seeding contract: rollout ``m`` (segment ``m // repeats``, repeat ``m % repeats``) is
started from ``draw_episode(np.random.default_rng(seeds[m]), ..., population, start)``,
which is exactly what ``CrossingEnv.reset(seed=seeds[m], options={"start_state": ...,
"population": ...})`` does, so the batch reproduces single episodes (tests/test_rollout.py).
One exception, the paper's: the segments of one pair share the individual (the drawn
non-policy parameter values) of the same repeat, the one drawn for the pair's first
segment in ``segments``. Full-length segments (one per pair) are unaffected.
``seeds`` derive from ``seed`` alone, so an objective compares populations under
common random numbers (the same belief and observation noise for every candidate).

Each rollout starts from its observed state: positions, speeds, heading and the
vehicle's acceleration from the data (``Pair.start_state``), a belief drawn around
the truth and a fresh ballistic step (both done by ``pedmujoco.sim.batch_reset.reset_many``,
which equals ``BatchSim.reset_one`` per episode, in one call). The simulated site is the
data set's geometry (``InteractionSet.site``).

After an agent reaches its goal the simulator stops moving it; the real agent keeps
going. So that both cover the real horizon, a finished agent is continued at its
last velocity (``continue_after_goal``, :mod:`fitting.evaluation.continuation`); a
collision freezes both. The flags ``ped_live``/``veh_live`` say which samples were
simulated.

This module is the loop and its checks; the record it returns is
:mod:`fitting.evaluation.rollout_record`, the seeds, streams and seeded sampling
:mod:`fitting.evaluation.rollout_seeds`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from data.derived.pair_sim import sim_config_for
from data.derived.segment_context import require_context, segment_contexts
from data.derived.splits import Segment, whole_pairs
from data.derived.splits import segments as data_segments
from fitting.evaluation.continuation import continue_at_constant_velocity
from fitting.evaluation.rollout_record import Rollouts
from fitting.evaluation.rollout_seeds import episode_seeds, episode_streams, seeded_policy_sampling
from fitting.measures.features import States, states_from_pairs
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.batch_reset import reset_many
from pedmujoco.sim.context import context_noise_count
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.start_states import EmbeddedStartSampler

_DT_TOL = 1e-9  # s


def full_segments(data: Any) -> list[Segment]:
    """One full-length segment per pair of an ``InteractionSet`` (or a list of pairs)."""
    return whole_pairs(data)


def split_segments(data: Any, seg_s: float = 2.0) -> list[Segment]:
    """``data.derived.splits.segments``: consecutive ``seg_s`` segments of every pair sharing
    their boundary samples (a 6 s pair at 0.1 s = samples 0..60 -> 0..20, 20..40,
    40..60), a shorter tail dropped; the start acceleration is the whole pair's central
    difference."""
    out = data_segments(data, seg_s)
    if not out:
        raise ValueError(f"split_segments: no pair is at least {seg_s} s long")
    return out


def check_dt(policy: JointPolicy, segments: Sequence[Segment], what: str = "policy") -> float:
    """The pairs' sampling step must equal the policy's control step; raise otherwise."""
    dt = float(policy.dt)
    for s in segments:
        if abs(float(s.dt) - dt) > _DT_TOL:
            raise ValueError(
                f"pair {s.pair_id}: dt {s.dt} s differs from the {what}'s control step "
                f"{dt} s; resample the data or use a policy trained at this dt")
    return dt


def rollout(
    policy: JointPolicy,
    variant: str | Variant,
    population: Population,
    segments: Sequence[Segment],
    repeats: int = 5,
    seed: int = 0,
    config: SimConfig | None = None,
    data: Any = None,
    deterministic: bool = False,
    continue_after_goal: bool = True,
    contexts: Sequence[ContextReplay | None] | None = None,
) -> Rollouts:
    """Simulate ``repeats`` rollouts of every segment in lockstep; see the module doc.

    Args:
        policy: any :class:`pedmujoco.envs.policy.JointPolicy`; its ``variant`` must be ``variant``.
        population: the fixed (mu, sigma) every rollout draws its individuals from.
        segments: from :func:`full_segments` or :func:`split_segments`.
        config: simulation settings; default = SimConfig at ``data.site`` and the policy's dt.
        data: the InteractionSet (for its site) when ``config`` is not given; in a run with
            context (``config.context_k > 0``) also where each segment's own context comes from.
        deterministic: passed to ``policy.act``; False samples the policy, as the paper does.
        contexts: one replay per segment (``data.derived.segment_context.segment_contexts``),
            made from ``data`` when not given; only in runs with context.
    """
    v = get_variant(variant)
    pv = get_variant(policy.variant)
    if pv.name != v.name:
        raise ValueError(f"policy is variant {pv.name!r} but the rollout was asked for {v.name!r}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if not segments:
        raise ValueError("rollout: no segments given")
    dt = check_dt(policy, segments)
    n_steps = np.array([s.n_steps for s in segments], dtype=np.int64)
    horizon = int(n_steps.max())
    cfg = config or sim_config_for(data, dt, horizon, policy=policy)
    if abs(cfg.dt - dt) > _DT_TOL:
        raise ValueError(f"config dt {cfg.dt} s differs from the policy's control step {dt} s")
    if cfg.max_steps < horizon:
        raise ValueError(f"config max_time {cfg.max_time} s is shorter than the longest segment "
                         f"({horizon * dt:.2f} s)")

    contexts = _segment_contexts(cfg, segments, contexts, data)
    m = len(segments) * repeats
    seg_idx = np.repeat(np.arange(len(segments)), repeats)
    rep_idx = np.tile(np.arange(repeats), len(segments))
    seeds = episode_seeds(seed, m)
    sim = BatchSim(m, v, cfg)
    # = draw_episode(default_rng(seed_i), ..., population, start_i) for each, bit for bit; the
    # streams of a (seed, episodes, steps) are drawn once (a fit's every point reuses them).
    starts = [segments[k].start_state() for k in seg_idx.tolist()]
    episodes = episode_streams(seeds, cfg.max_steps).draws(population, starts)
    # The paper: the 2 s segments of a pair share the drawn non-policy parameter values.
    # Repeat r of every segment of a pair takes the individual drawn for repeat r of the
    # pair's first segment here; its own noise and belief draws are kept.
    individual: dict[tuple[str, int], dict[str, float]] = {}
    draws = []
    for i, d in enumerate(episodes):
        key = (segments[seg_idx[i]].pair_id, int(rep_idx[i]))
        draws.append(d._replace(individual=individual.setdefault(key, d.individual)))
    ep_contexts = None
    if contexts is not None:  # each rollout replays its own segment's context
        ep_contexts = [contexts[k] for k in seg_idx.tolist()]
        for i, c in enumerate(ep_contexts):
            n_peds = context_noise_count(v, c)
            if n_peds:  # its noise comes after every other draw: draw_episode, the same draws before it
                d = draw_episode(np.random.default_rng(int(seeds[i])), EmbeddedStartSampler(), cfg.max_steps,
                                 population=population, start=starts[i], n_context_peds=n_peds)
                draws[i] = d._replace(individual=draws[i].individual)
    if ep_contexts is None:
        reset_many(sim, np.arange(m), draws)  # = reset_one for each, bit for bit, in one call
    else:
        if sim.context is not None:  # the storage of the largest replay once, not grown per episode
            sim.context.reserve(max(c.n_tracks for c in ep_contexts if c is not None),
                                max(c.n_peds for c in ep_contexts if c is not None))
        reset_many(sim, np.arange(m), draws, ep_contexts)

    t = horizon + 1
    rec = {k: np.empty((m, t)) for k in ("ped_x", "ped_y", "ped_speed", "ped_heading", "veh_x", "veh_y",
                                         "veh_speed", "gaze", "veh_target", "veh_accel")}
    ped_live = np.empty((m, t), dtype=bool)
    veh_live = np.empty((m, t), dtype=bool)

    def record(k: int) -> None:
        for name, arr in (("ped_x", sim.ped.x), ("ped_y", sim.ped.y), ("ped_speed", sim.gait.speed),
                          ("ped_heading", sim.ped.heading), ("veh_x", sim.veh.x), ("veh_y", sim.veh.y),
                          ("veh_speed", sim.veh.speed), ("gaze", sim.ped.gaze),
                          ("veh_target", sim.veh.target), ("veh_accel", sim.veh.accel)):
            rec[name][:, k] = arr

    record(0)
    ped_live[:, 0] = True
    veh_live[:, 0] = True
    with seeded_policy_sampling(seed):
        for k in range(1, t):
            # Sample k of an agent is simulated when the agent was still moving during step k.
            ped_live[:, k] = ~(sim.ped.done | sim.ended)
            veh_live[:, k] = ~(sim.veh.done | sim.ended)
            obs_ped, obs_veh = sim.observe()
            # float32, as CrossingEnv hands them out (and as the networks compute).
            a_ped, a_veh = policy.act(obs_ped.astype(np.float32), obs_veh.astype(np.float32),
                                      deterministic)
            sim.step(np.asarray(a_ped, dtype=float), np.asarray(a_veh, dtype=float))
            record(k)

    collided = sim.collided.copy()
    context_collided = None if sim.context is None else sim.context.collided.copy()
    if continue_after_goal:  # a collision, with the pedestrian or a context body, freezes both
        hit = collided if context_collided is None else collided | context_collided
        frozen = np.broadcast_to(hit[:, None], (m, t))
        continue_at_constant_velocity(rec["ped_x"], rec["ped_y"], rec["ped_speed"], rec["ped_heading"],
                                       ped_live, frozen, dt)
        continue_at_constant_velocity(rec["veh_x"], rec["veh_y"], rec["veh_speed"], None,
                                       veh_live, frozen, dt)
    length = n_steps[seg_idx] + 1
    pad = np.arange(t)[None, :] >= length[:, None]
    for a in rec.values():
        a[pad] = np.nan
    states = States(dt, length, rec["ped_x"], rec["ped_y"], rec["ped_speed"], rec["ped_heading"],
                    rec["veh_x"], rec["veh_y"], rec["veh_speed"])
    return Rollouts(states, seg_idx, rep_idx, list(segments), rec["gaze"], rec["veh_target"],
                    rec["veh_accel"], ped_live & ~pad, veh_live & ~pad, collided, seeds, population, v.name,
                    context_collided)


Replays = Sequence[ContextReplay | None]


def _segment_contexts(cfg: SimConfig, segments: Sequence[Segment], contexts: Replays | None,
                      data: Any) -> list[ContextReplay | None] | None:
    """The segments' contexts in a run with context (given, or made from ``data``); None without."""
    if not cfg.context_k:
        if contexts is not None:
            raise ValueError("rollout: contexts given to a run without context (SimConfig.context_k 0)")
        return None
    if contexts is None:
        if data is None:
            raise ValueError(f"rollout: a run with context (context_k {cfg.context_k}) needs the "
                             "segments' contexts (contexts=, or data= with context tracks)")
        require_context(data, f"a run with context_k {cfg.context_k}", "rollout: the data set")
        contexts = segment_contexts(data, segments, cfg.dt, cfg.max_steps + 1)
    if len(contexts) != len(segments):
        raise ValueError(f"rollout: {len(contexts)} contexts for {len(segments)} segments")
    return list(contexts)


def replay(segments: Sequence[Segment], repeats: int = 5) -> Rollouts:
    """The real data as a model: every repeat is the real trajectory (the best possible
    scores: ADE = FDE = 0, the reverse view at its maximum)."""
    real = states_from_pairs(segments)
    m = len(segments) * repeats
    seg_idx = np.repeat(np.arange(len(segments)), repeats)
    rep_idx = np.tile(np.arange(repeats), len(segments))
    st = real.take(seg_idx)
    nan = np.full(st.shape, np.nan)
    valid = st.valid()
    accel = np.full(st.shape, np.nan)
    for i, s in enumerate(segments):
        accel[seg_idx == i, : len(s.t)] = s.veh_accel
    return Rollouts(st, seg_idx, rep_idx, list(segments), nan.copy(), nan.copy(), accel, valid, valid,
                    np.zeros(m, dtype=bool), np.full(m, -1, dtype=np.int64), None, "human")
