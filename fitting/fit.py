"""Fit the population parameters to real data by Bayesian optimisation (paper, Methods,
"Fitting of non-policy parameters"; Discussion, the 3-fold check).

    python -m fitting.fit --run RUN_DIR --data PATH [--iters 500] [--initial 100]
        [--repeats 5] [--segment 2.0] [--seed 0] [--folds 3] [--resume] --out DIR

The objective is ``fitting.objective.Objective``: the composite NLL of ``--repeats``
rollouts per ``--segment`` s segment of the real pairs, under common random numbers
(the same episode seeds, and the same torch seed for the SAC actors' sampling, for
every candidate), minimised with ``skopt.gp_minimize`` and Expected Improvement over
the paper's ranges (``pedmujoco.params.PARAM_RANGES``), for the parameters the run's
variant has (``Variant.params``). NC has none: the command then scores the policy once
and writes a result with an empty ``best``.

``--run`` may be repeated, as ``DIR`` or ``NAME=DIR`` (``DIR`` may also be
``constant:VARIANT``, the cheap test policy): every run is fitted on the same data and
segments and the runs are ranked. ``--folds K`` splits the pairs into K folds (all
segments of a pair in one fold); per fold every run is fitted on the other folds and
scored on this one. Outputs (all written atomically) and decisions: docs/fitting.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from itertools import product
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from data.canonical import load_set, make_set
from data.splits import kfold_pairs, segments
from fitting.bo import BOResult, BOSettings, Evaluation, minimise
from fitting.evaluate import EvaluationError
from fitting.evaluate import load_policy as _load
from fitting.objective import OBJECTIVES, Objective
from pedmujoco.atomic import atomic_path, atomic_write_text
from pedmujoco.destinations import check_out_folder, check_resume_context
from pedmujoco.params import PARAM_FLOORS, PARAM_RANGES, population_keys
from pedmujoco.variants import get_variant

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt  # noqa: E402

NU_MAX = math.pi / 2  # rad; eq. (1) takes tan(arctan(h/d) + nu): nu >= pi/2 has no meaning


class FitError(ValueError):
    """Bad command-line input or data; the message names the argument or file."""


# --------------------------------------------------------------------------- bounds


def physical_limits(key: str) -> tuple[float, float]:
    """The widest (low, high) a bound of ``key`` (``mu_nu_ped``..) may take, and why.

    Means: at or above the individual floor of ``pedmujoco.params.PARAM_FLOORS``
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
    """The seeded objective (``fitting.objective.Objective``): "nll" = the paper's composite
    NLL, "reverse" = the reverse composite NLL on the same rollouts."""
    if kind not in OBJECTIVES:
        raise FitError(f"--objective must be one of {OBJECTIVES}, got {kind!r}")
    # fitting.rollout seeds the SAC actors' sampling from ``seed`` on every call.
    return Objective(policy, data, repeats=repeats, seed=seed, seg_s=segment_s, kind=kind)


# --------------------------------------------------------------------------- outputs


def convergence_plot(result: BOResult, n_initial: int, path: Path, title: str = "") -> None:
    """Every evaluation's NLL and the best so far; the shaded part is the random start."""
    y = np.array([e.nll for e in result.evaluations])
    it = np.arange(1, len(y) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.axvspan(0.5, min(n_initial, len(y)) + 0.5, color="0.92", label="random initial points")
    ax.plot(it, y, ".", ms=3, color="0.5", label="evaluation")
    ax.plot(it, np.minimum.accumulate(y), "-", color="C0", label="best so far")
    ax.set(xlabel="evaluation", ylabel="composite NLL (nats)", title=title or "convergence")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def write_json(path: Path, doc: Mapping[str, Any]) -> None:
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


# --------------------------------------------------------------------------- one fit


def fit_one(objective: Callable[[dict[str, float]], float], variant: str,
            bounds: Mapping[str, tuple[float, float]], settings: BOSettings, out: Path,
            resume: bool, context: Mapping[str, Any], progress: bool, label: str) -> BOResult:
    """Fit one run into ``out`` (result.json, fit.json, checkpoint.json, convergence.png)."""
    out.mkdir(parents=True, exist_ok=True)
    if not bounds:
        # NC (or any variant without non-policy parameters): nothing to fit, one score.
        y = float(objective({}))
        res = BOResult([], {}, y, [Evaluation({}, y)], {})
    else:
        res = minimise(objective, bounds, settings, checkpoint=out / "checkpoint.json",
                       resume=resume, context=context, progress=progress, desc=label)
        convergence_plot(res, settings.n_initial, out / "convergence.png", f"{label} ({variant})")
    write_json(out / "result.json", res.to_json())
    write_json(out / "fit.json", {
        "variant": variant, "fitted": list(bounds), "bounds": {k: list(v) for k, v in bounds.items()},
        "settings": asdict(settings), "context": dict(context),
        "timing_s": res.timing_s, "optimiser_s_per_evaluation": res.optimiser_s,
        "note": "" if bounds else f"variant {variant} has no non-policy parameter: scored once",
    })
    return res


# --------------------------------------------------------------------------- command


def _ranking(scores: Mapping[str, float]) -> list[str]:
    return sorted(scores, key=lambda k: (scores[k], k))


def run(a: argparse.Namespace) -> dict[str, Any]:
    settings = BOSettings(n_calls=a.iters, n_initial=a.initial, seed=a.seed,
                          acq_optimizer=a.acq_optimizer, n_points=a.n_points,
                          gp_restarts=a.gp_restarts, gp_refit_every=a.gp_refit_every)
    if a.repeats < 1:
        raise FitError(f"--repeats must be >= 1, got {a.repeats}")
    runs = parse_runs(a.run)
    out = Path(a.out)
    check_out_folder(out, "--out", resume=a.resume)  # before any work (issue 12, item 4)
    data = load_data(a.data, a.segment)
    policies = {r.label: policy_for_fit(r, data) for r in runs}
    variants = {k: get_variant(p.variant).name for k, p in policies.items()}
    bounds = dict(zip(variants, bounds_for(list(variants.values()), a.bound), strict=True))
    progress = not a.no_progress

    def context(label: str, fold: int | None) -> dict[str, Any]:
        spec = runs[[r.label for r in runs].index(label)].spec
        return {"objective": a.objective, "run": spec, "data": str(a.data),
                "repeats": a.repeats, "segment_s": a.segment, "folds": a.folds, "fold": fold,
                "fold_seed": a.fold_seed}

    single = len(runs) == 1

    def folder(label: str, fold: int | None) -> Path:
        return (out if single else out / label) if fold is None else out / label / f"fold{fold}"

    if a.resume:  # each folder continues its own fit only, all checked before any is written
        for r, i in product(runs, [None] if a.folds is None else range(a.folds)):
            check_resume_context(folder(r.label, i), ("fit.json", "checkpoint.json"), context(r.label, i))
    summary: dict[str, Any] = {"runs": {r.label: {"spec": r.spec, "variant": variants[r.label]}
                                        for r in runs}}
    if a.folds is None:
        scores = {}
        for r in runs:
            obj = make_objective(policies[r.label], data, a.repeats, a.seed, a.segment, a.objective)
            res = fit_one(obj, variants[r.label], bounds[r.label], settings, folder(r.label, None), a.resume,
                          context(r.label, None), progress, r.label)
            scores[r.label] = res.nll
            summary["runs"][r.label].update(best=res.best, nll=res.nll)
        summary["ranking"] = _ranking(scores)
        if not single:
            write_json(out / "summary.json", summary)
        return summary

    if not 2 <= a.folds <= len(data.pairs):
        raise FitError(f"--folds must be in [2, {len(data.pairs)}] (pairs in {a.data}), got {a.folds}")
    folds = kfold_pairs(data, a.folds, seed=a.fold_seed)
    per_fold = []
    for i, fold in enumerate(folds):
        train, test = subset(data, fold.train), subset(data, fold.test)
        for name, part in (("training", train), ("validation", test)):
            if not segments(part, a.segment):
                raise FitError(f"{a.data}: fold {i} has no usable {a.segment} s segment in its "
                               f"{name} part; use fewer --folds")
        entry: dict[str, Any] = {"fold": i, "test_pairs": [p.pair_id for p in fold.test],
                                 "train": {}, "test": {}}
        for r in runs:
            obj = make_objective(policies[r.label], train, a.repeats, a.seed, a.segment, a.objective)
            res = fit_one(obj, variants[r.label], bounds[r.label], settings,
                          folder(r.label, i), a.resume, context(r.label, i), progress,
                          f"{r.label} fold {i}")
            score = make_objective(policies[r.label], test, a.repeats, a.seed, a.segment, a.objective)
            entry["train"][r.label] = res.nll
            entry["test"][r.label] = float(score(dict(res.best)))
            entry.setdefault("best", {})[r.label] = res.best
        entry["ranking"] = _ranking(entry["test"])
        per_fold.append(entry)
    for r in runs:
        t = np.array([f["test"][r.label] for f in per_fold])
        summary["runs"][r.label].update(test_nll_mean=float(t.mean()), test_nll_sd=float(t.std(ddof=1)),
                                        test_nll=t.tolist())
    summary["folds"] = per_fold
    summary["ranking"] = _ranking({k: v["test_nll_mean"] for k, v in summary["runs"].items()})
    summary["rankings_agree"] = all(f["ranking"] == summary["ranking"] for f in per_fold)
    write_json(out / "folds.json", summary)
    atomic_write_text(out / "folds.md", folds_table(summary))
    return summary


def folds_table(summary: Mapping[str, Any]) -> str:
    """Markdown: validation NLL per fold and run, mean +- sd, ranking per fold."""
    runs = list(summary["runs"])
    folds = summary["folds"]
    head = "| run | variant | " + " | ".join(f"fold {f['fold']}" for f in folds) + " | mean ± sd |"
    lines = [head, "|" + "---|" * (len(folds) + 3)]
    for r in runs:
        s = summary["runs"][r]
        cells = " | ".join(f"{f['test'][r]:.4f}" for f in folds)
        ms = f"{s['test_nll_mean']:.4f} ± {s['test_nll_sd']:.4f}"
        lines.append(f"| {r} | {s['variant']} | {cells} | {ms} |")
    lines += ["", "Validation composite NLL (nats; lower is better), parameters fitted on the other "
              "folds.", ""]
    for f in folds:
        lines.append(f"- fold {f['fold']} ranking: {' < '.join(f['ranking'])}")
    lines.append(f"- ranking by mean: {' < '.join(summary['ranking'])}"
                 f" ({'the same in every fold' if summary['rankings_agree'] else 'folds disagree'})")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m fitting.fit", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--run", action="append", default=[], metavar="[NAME=]RUN_DIR",
                    help="training run folder (repeat to fit and rank several); constant:VARIANT "
                         "for the cheap test policy")
    ap.add_argument("--data", required=True, help="canonical CSV (its .meta.json beside it)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--iters", type=int, default=500, help="objective evaluations in total (paper: 500)")
    ap.add_argument("--initial", type=int, default=100, help="initial random points (paper: 100)")
    ap.add_argument("--repeats", type=int, default=5, help="rollouts per segment (paper: 5)")
    ap.add_argument("--segment", type=float, default=2.0, help="segment length, s (paper: 2)")
    ap.add_argument("--seed", type=int, default=0, help="optimiser and rollout seed (common random numbers)")
    ap.add_argument("--objective", default="nll", choices=OBJECTIVES,
                    help="nll: the paper's composite NLL (model samples under the real KDE); "
                         "reverse: real values under the model's histograms; bounded: the forward NLL "
                         "with the density floored 3 bandwidths past the real data (docs/fitting.md)")
    ap.add_argument("--folds", type=int, default=None, help="K-fold check over pairs (paper: 3)")
    ap.add_argument("--fold-seed", type=int, default=0, help="seed of the fold assignment")
    ap.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    ap.add_argument("--bound", action="append", default=[], metavar="NAME=LOW:HIGH",
                    help="override one bound (within the physical range)")
    ap.add_argument("--acq-optimizer", default="sampling", choices=["sampling", "lbfgs"], help="EI maximiser")
    ap.add_argument("--n-points", type=int, default=BOSettings.n_points,
                    help="candidate points EI is evaluated at per iteration")
    ap.add_argument("--gp-restarts", type=int, default=BOSettings.gp_restarts,
                    help="extra restarts of the GP hyper-parameter fit")
    ap.add_argument("--gp-refit-every", type=int, default=BOSettings.gp_refit_every,
                    help="optimise the GP's kernel hyper-parameters on every k-th iteration only")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        summary = run(a)
    except (ValueError, OSError) as e:  # FitError, DataFormatError, RunError, CheckpointMismatch
        print(f"error: {e}", file=sys.stderr)
        return 2
    for label, s in summary["runs"].items():
        if "nll" in s:
            print(f"{label} ({s['variant']}): NLL {s['nll']:.4f} at {s['best']}")
        else:
            print(f"{label} ({s['variant']}): validation NLL {s['test_nll_mean']:.4f} ± "
                  f"{s['test_nll_sd']:.4f} over {len(s['test_nll'])} folds")
    print("ranking:", " < ".join(summary["ranking"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
