"""What a population fit is made of: each variant's parameter bounds, the runs to fit, the
data cut into segments and the seeded objective (the library of ``python -m fitting.fit``).

Why apart from the command: the study fits folds through these functions, not through
the command line (issue 29).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from data.canonical.load import load_set, make_set
from data.derived.splits import segments
from fitting.evaluation.models import EvaluationError
from fitting.evaluation.models import load_policy as _load
from fitting.evaluation.objective import OBJECTIVES, Objective
from pedmujoco.humans.params import PARAM_FLOORS, PARAM_RANGES, population_keys
from pedmujoco.task.variants import get_variant

NU_MAX = math.pi / 2  # rad; eq. (1) takes tan(arctan(h/d) + nu): nu >= pi/2 has no meaning


class FitError(ValueError):
    """Bad command-line input or data; the message names the argument or file."""


# --------------------------------------------------------------------------- bounds


def physical_limits(key: str) -> tuple[float, float]:
    """The widest (low, high) a bound of ``key`` (``mu_nu_ped``..) may take, and why.

    Means: at or above the individual floor of ``pedmujoco.humans.params.PARAM_FLOORS``
    (w_veh >= 1: a low-pass constant below 1 overshoots its target); angular noise
    below pi/2 rad. Standard deviations: >= 0.
    """
    kind, name = key.split("_", 1)
    if name not in PARAM_RANGES or kind not in ("mu", "sigma"):
        raise FitError(f"unknown population parameter {key!r}; known: {population_keys()}")
    hi = NU_MAX if name.startswith("nu") and kind == "mu" else math.inf
    lo = PARAM_FLOORS[name] if kind == "mu" else 0.0
    return lo, hi


def default_bounds(variant: str) -> dict[str, tuple[float, float]]:
    """The paper's ranges for the parameters ``variant`` has, in canonical order."""
    out = {}
    for name in get_variant(variant).params:
        (ml, mh), (sl, sh) = PARAM_RANGES[name]
        out[f"mu_{name}"] = (ml, mh)
        out[f"sigma_{name}"] = (sl, sh)
    return out


def parse_bound(text: str) -> tuple[str, tuple[float, float]]:
    """``NAME=LOW:HIGH`` -> (NAME, (LOW, HIGH)), checked against the physical limits."""
    try:
        key, rng = text.split("=", 1)
        lo_s, hi_s = rng.split(":", 1)
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise FitError(f"--bound {text!r}: expected NAME=LOW:HIGH, e.g. mu_w_veh=1:10") from None
    key = key.strip()
    plo, phi = physical_limits(key)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FitError(f"--bound {text!r}: need finite LOW < HIGH")
    if lo < plo or hi > phi:
        raise FitError(f"--bound {text!r}: outside the physical range [{plo}, {phi}] of {key} "
                       "(means at or above the individual floor, w_veh >= 1, nu < pi/2 rad; "
                       "standard deviations >= 0)")
    return key, (lo, hi)


def bounds_for(variants: Sequence[str], overrides: Sequence[str]) -> list[dict[str, tuple[float, float]]]:
    """Default bounds per variant with the ``--bound`` overrides applied to the variants
    that have the parameter; an override no variant has is refused (a typo, most likely)."""
    parsed = [parse_bound(t) for t in overrides]
    out = [default_bounds(v) for v in variants]
    for text, (key, rng) in zip(overrides, parsed, strict=True):
        if not any(key in b for b in out):
            raise FitError(f"--bound {text!r}: no run's variant ({', '.join(variants)}) has {key}")
        for b in out:
            if key in b:
                b[key] = rng
    return out


# --------------------------------------------------------------------------- runs and data


@dataclass(frozen=True)
class RunSpec:
    label: str  # output folder name and ranking label
    spec: str  # run folder or constant:VARIANT


def parse_runs(texts: Sequence[str]) -> list[RunSpec]:
    """``--run`` values: ``DIR`` or ``NAME=DIR``; labels default to the folder name."""
    if not texts:
        raise FitError("give at least one --run RUN_DIR")
    out = []
    for t in texts:
        if "=" in t and not t.startswith(("constant:", "random:")):
            label, spec = t.split("=", 1)
        else:
            spec = t
            label = spec.replace(":", "_") if ":" in spec else Path(spec.rstrip("/")).name
        if not label or not all(c.isalnum() or c in "-_." for c in label):
            raise FitError(f"--run {t!r}: label {label!r} must be letters, digits, '-', '_', '.'")
        out.append(RunSpec(label, spec))
    labels = [r.label for r in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise FitError(f"--run: duplicate label(s) {dup}; name them with NAME=DIR")
    return out


def policy_for_fit(run: RunSpec, data: Any) -> Any:
    """The JointPolicy of a run (the evaluator's loader: SAC run, BC folder, constant:V)."""
    if run.spec in ("replay",) or run.spec.startswith("random:"):
        raise FitError(f"--run {run.spec!r}: cannot be fitted (no population, or no fixed policy)")
    try:
        return _load(run.label, run.spec, data)
    except EvaluationError as e:
        raise FitError(f"--run {run.spec}: {e}") from e


def load_data(path: str, segment_s: float) -> Any:
    """The canonical set, refused with a clear error if it has no usable segment."""
    if not segment_s > 0:
        raise FitError(f"--segment must be > 0 s, got {segment_s}")
    data = load_set(path)
    if not segments(data, segment_s):
        longest = max((p.duration for p in data.pairs), default=0.0)
        raise FitError(f"{path}: no usable {segment_s} s segment: {len(data.pairs)} pair(s), the "
                       f"longest {longest:.2f} s; a segment needs a pair at least that long")
    return data


def subset(data: Any, pairs: Sequence[Any]) -> Any:
    """An InteractionSet of some of ``data``'s pairs, at ``data``'s site."""
    return make_set(list(pairs), data.source, data.dt, site=data.site, extra=data.extra)


# --------------------------------------------------------------------------- objective


def make_objective(policy: Any, data: Any, repeats: int, seed: int, segment_s: float,
                   kind: str = "nll") -> Objective:
    """The seeded objective (``fitting.evaluation.objective.Objective``): "nll" = the paper's composite
    NLL, "reverse" = the reverse composite NLL on the same rollouts."""
    if kind not in OBJECTIVES:
        raise FitError(f"--objective must be one of {OBJECTIVES}, got {kind!r}")
    # fitting.evaluation.rollout seeds the SAC actors' sampling from ``seed`` on every call.
    return Objective(policy, data, repeats=repeats, seed=seed, seg_s=segment_s, kind=kind)
