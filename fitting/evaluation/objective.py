"""The fitting objective: composite NLL of a population's rollouts against the real segments.

Built once per (policy, data): segments, the real data's reference and the episode
seeds are fixed, so calls differ only in the population (common random numbers), which
is what Bayesian optimisation (``fitting.optimise.bo``) needs from a noisy simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from data.derived.pair_sim import sim_config_for
from data.derived.segment_context import require_context, segment_contexts
from fitting.evaluation.rollout import check_dt, rollout, split_segments
from fitting.evaluation.rollout_record import Rollouts
from fitting.measures.features import FEATURES, compute_features, states_from_pairs
from fitting.measures.metrics import RealReference, composite, feature_nll, reverse_nll
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import get_variant

OBJECTIVES = ("nll", "reverse", "bounded")
"""Forward (the paper's), reverse, and bounded forward composite NLL (docs/fitting.md)."""


class ObjectiveResult(NamedTuple):
    nll: float  # composite NLL (nats), the value the fitter minimises
    features: dict[str, float]  # per-feature NLL
    rollouts: Rollouts


class Objective:
    """Composite NLL on the real pairs' ``seg_s`` segments for a given Population.

    ``kind="nll"`` is the paper's forward NLL (model samples under a KDE of the real data);
    ``kind="reverse"`` the Waymo-style reverse NLL (``fitting.measures.metrics.reverse_nll``: real
    values under each segment's histogram of model samples), on the same segments, seeds
    and rollouts; ``kind="bounded"`` the forward NLL with the density floored a few bandwidths
    past the real data (``fitting.measures.feature_kde.BOUNDED_FLOOR_BW``), so one far sample cannot
    decide the composite. Why more than one: the forward NLL rewards a population that
    makes behaviour *less variable* and nearer the real mode; the recovery test (docs/fitting.md) shows
    the driver's low-pass w_veh pulled to its lower bound by it and recovered by the
    reverse one.

    Built once per (policy, data): the segments, the real data's KDEs (fitted on the
    segments' real features, the same samples the rollouts are compared with) and the
    episode seeds are fixed, so calls differ only in the population (common random
    numbers). ``objective(population)`` -> float; ``objective.details(population)``.
    """

    def __init__(self, policy: JointPolicy, data: Any, repeats: int = 5, seed: int = 0,
                 seg_s: float = 2.0, features: Sequence[str] | None = None,
                 config: SimConfig | None = None, deterministic: bool = False,
                 kind: str = "nll") -> None:
        if kind not in OBJECTIVES:
            raise ValueError(f"objective kind must be one of {OBJECTIVES}, got {kind!r}")
        self.kind = kind
        self.policy = policy
        self.variant = get_variant(policy.variant).name
        self.data = data
        self.repeats = repeats
        self.seed = seed
        self.deterministic = deterministic
        self.segments = split_segments(data, seg_s)
        dt = check_dt(policy, self.segments)
        self.config = config or sim_config_for(data, dt, max(s.n_steps for s in self.segments),
                                              policy=policy)
        self.contexts = None  # runs with context: each segment's own, made once
        if self.config.context_k:
            require_context(data, f"the run (context_k {self.config.context_k})", "the fitting data set")
            self.contexts = segment_contexts(data, self.segments, dt, self.config.max_steps + 1)
        self.real_states = states_from_pairs(self.segments)
        self.real_features = compute_features(self.real_states)
        self.reference = RealReference.fit(self.real_features, tuple(features or FEATURES))
        self.n_calls = 0

    def details(self, population: Population | Mapping[str, float]) -> ObjectiveResult:
        """``population``: a Population, or flat ``{"mu_nu_ped": ..}`` (missing keys: the
        midpoint of the paper's ranges), as the optimiser hands its points over."""
        if not isinstance(population, Population):
            population = Population.from_flat(population)

        r = rollout(self.policy, self.variant, population, self.segments, self.repeats, self.seed,
                    config=self.config, deterministic=self.deterministic, contexts=self.contexts)
        model = compute_features(r.states)
        if self.kind in ("nll", "bounded"):
            per = feature_nll(self.reference, model, r.segment, len(self.segments),
                              bounded=self.kind == "bounded")
        else:
            per = reverse_nll(self.reference, model, self.real_features, r.segment, len(self.segments))
        self.n_calls += 1
        return ObjectiveResult(composite(per), per, r)

    def __call__(self, population: Population | Mapping[str, float]) -> float:
        return self.details(population).nll
