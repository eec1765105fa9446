"""The models an evaluation scores: ``--model NAME=SPEC`` loaded as policies, each with the
population it is scored at (one choice for the report, the study and the fitter)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from data.derived.pair_sim import sim_config_for
from data.derived.segment_context import NoContextError, require_context
from data.derived.start_extent import extent_warning
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.task.scoring import scoring_population
from pedmujoco.task.variants import VARIANTS, get_variant
from training.loader import load_policy as load_any_policy


class EvaluationError(ValueError):
    """Bad command-line input; the message names the model, file or argument."""


@dataclass
class ModelSpec:
    name: str
    spec: str
    policy: JointPolicy | None  # None = replay
    population: Population | None
    population_source: str
    warnings: list[str] = field(default_factory=list)


def parse_pairs(items: Sequence[str], what: str) -> list[tuple[str, str]]:
    out = []
    for it in items:
        if "=" not in it:
            raise EvaluationError(f"--{what} {it!r}: expected NAME=VALUE")
        name, value = it.split("=", 1)
        if not name or not value:
            raise EvaluationError(f"--{what} {it!r}: expected NAME=VALUE")
        out.append((name, value))
    return out


def load_population(path: str | Path) -> Population:
    """A fit result (``{"best": {"mu_nu_ped": .., ...}}``) as a Population."""
    try:
        return Population.from_fit_result(path)
    except ValueError as e:
        raise EvaluationError(str(e)) from e


def load_policy(name: str, spec: str, data: Any) -> JointPolicy | None:
    """A JointPolicy for ``--model NAME=SPEC`` (None for ``replay``); see the module doc.

    Everything but ``replay`` goes through ``training.loader.load_policy``; a BC folder is
    simulated at the data set's site and dt, a run folder named after a variant must be
    that variant's. A run whose extent the data's start states leave is warned about."""
    if spec == "replay":
        return None
    try:
        policy = load_any_policy(spec, variant=name if name in VARIANTS else None,
                                 config=sim_config_for(data, float(data.dt), 1))
    except (OSError, KeyError, ValueError) as e:  # RunError is a ValueError
        raise EvaluationError(f"model {name}: {e}") from e
    k = getattr(getattr(policy, "sim_config", None), "context_k", 0)
    if k:  # a run with context rolls each pair out with its own context: the data must have it
        try:
            require_context(data, f"model {name} ({spec}, context_k {k})",
                            f"the data set (source {data.source!r}, {len(data.pairs)} pairs)")
        except NoContextError as e:
            raise EvaluationError(str(e)) from e
    ext_warn = policy_extent_warning(policy, data, f"model {name}")  # evaluation and fitting
    if ext_warn:
        print(ext_warn, file=sys.stderr)
    return policy


def policy_extent_warning(policy: Any, data: Any, who: str) -> str | None:
    """The warning when ``data``'s start states lie outside the extent ``policy`` (a trained
    run) was trained in: the numbers training's check gives (``data.derived.start_extent``);
    None otherwise."""
    run_cfg = getattr(policy, "sim_config", None)
    if run_cfg is None or not hasattr(data, "pairs"):
        return None
    return extent_warning(data, run_cfg.extent, who)


def population_for(name: str, policy: JointPolicy | None, fit: str | None) -> tuple[Population | None, str]:
    """The population a model is scored at and where it comes from: the fit result when
    given, else the midpoint of the paper's ranges (``Population.scoring``); a replay has none."""
    if policy is None:
        if fit is not None:
            raise EvaluationError(f"--fit {name}: a replay has no population")
        return None, "n/a (replay of the real data)"
    return scoring_population(get_variant(policy.variant), load_population(fit) if fit else None, fit)


def model_specs(data: Any, models: Sequence[tuple[str, str]], fits: dict[str, str]) -> list[ModelSpec]:
    """The models of ``--model NAME=SPEC`` loaded, each with its population and the warnings
    of a site or extent the data leave (printed as they are found)."""
    names = [n for n, _ in models]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise EvaluationError(f"--model: duplicate name(s) {sorted(dup)}")
    unknown = set(fits) - set(names)
    if unknown:
        raise EvaluationError(f"--fit for unknown model(s) {sorted(unknown)}; models: {names}")
    specs = []
    for name, spec in models:
        policy = load_policy(name, spec, data)
        pop, src = population_for(name, policy, fits.get(name))
        warn = []
        site = getattr(policy, "geometry", None)
        if site is not None and site != data.site:
            warn.append(f"model {name} was trained at site {site.to_dict()}, evaluated at the data's "
                        f"site {data.site.to_dict()}")
            print(f"warning: {warn[-1]}", file=sys.stderr)
        ext_warn = policy_extent_warning(policy, data, f"model {name}")  # printed at load
        if ext_warn:
            warn.append(ext_warn)
        specs.append(ModelSpec(name, spec, policy, pop, src, warn))
    return specs
