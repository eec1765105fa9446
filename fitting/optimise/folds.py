"""Fitting runs into their folders and the K-fold check over pairs (paper, Discussion):
``fit_one`` (one BO run and its outputs), ``fit_runs`` (every run on all data, ranked),
``cross_validate`` (every run per fold); the per-fold summary is
``fitting.measures.folds``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from data.derived.splits import kfold_pairs, segments
from fitting.measures.folds import fold_summary, folds_table, ranking
from fitting.optimise.bo import BOResult, minimise
from fitting.optimise.bo_checkpoint import Evaluation
from fitting.optimise.bo_settings import BOSettings
from fitting.optimise.setup import (
    FitError,
    bounds_for,
    load_data,
    make_objective,
    parse_runs,
    policy_for_fit,
    subset,
)
from pedmujoco.task.variants import get_variant
from pedmujoco.tools.atomic import atomic_write_text
from pedmujoco.tools.destinations import check_out_folder, check_resume_context
from pedmujoco.tools.figures import save_figure

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt  # noqa: E402


@dataclass(frozen=True)
class FitJob:
    """What ``python -m fitting.fit`` asks for (one field per option, the same names)."""

    run: Sequence[str]
    data: str
    out: str
    iters: int = 500
    initial: int = 100
    repeats: int = 5
    segment: float = 2.0
    seed: int = 0
    objective: str = "nll"
    folds: int | None = None
    fold_seed: int = 0
    resume: bool = False
    bound: Sequence[str] = field(default_factory=list)
    acq_optimizer: str = "sampling"
    n_points: int = BOSettings.n_points
    gp_restarts: int = BOSettings.gp_restarts
    gp_refit_every: int = BOSettings.gp_refit_every
    no_progress: bool = False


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
    save_figure(fig, path, dpi=120)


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


@dataclass(frozen=True)
class _Plan:
    """A job's runs resolved: their policies, variants, bounds, folders and fit contexts."""

    job: FitJob
    labels: list[str]
    specs: dict[str, str]
    policies: dict[str, Any]
    variants: dict[str, str]
    bounds: dict[str, dict[str, tuple[float, float]]]
    settings: BOSettings

    def context(self, label: str, fold: int | None) -> dict[str, Any]:
        a = self.job
        return {"objective": a.objective, "run": self.specs[label], "data": str(a.data),
                "repeats": a.repeats, "segment_s": a.segment, "folds": a.folds, "fold": fold,
                "fold_seed": a.fold_seed}

    def folder(self, label: str, fold: int | None) -> Path:
        out = Path(self.job.out)
        single = len(self.labels) == 1
        return (out if single else out / label) if fold is None else out / label / f"fold{fold}"

    def fit(self, label: str, data: Any, fold: int | None) -> BOResult:
        a = self.job
        obj = make_objective(self.policies[label], data, a.repeats, a.seed, a.segment, a.objective)
        return fit_one(obj, self.variants[label], self.bounds[label], self.settings,
                       self.folder(label, fold), a.resume, self.context(label, fold),
                       not a.no_progress, label if fold is None else f"{label} fold {fold}")


def _plan(a: FitJob) -> tuple[_Plan, Any]:
    """The job checked and resolved, the data loaded; nothing written yet."""
    settings = BOSettings(n_calls=a.iters, n_initial=a.initial, seed=a.seed,
                          acq_optimizer=a.acq_optimizer, n_points=a.n_points,
                          gp_restarts=a.gp_restarts, gp_refit_every=a.gp_refit_every)
    if a.repeats < 1:
        raise FitError(f"--repeats must be >= 1, got {a.repeats}")
    runs = parse_runs(a.run)
    check_out_folder(Path(a.out), "--out", resume=a.resume)  # before any work (issue 12, item 4)
    data = load_data(a.data, a.segment)
    policies = {r.label: policy_for_fit(r, data) for r in runs}
    variants = {k: get_variant(p.variant).name for k, p in policies.items()}
    bounds = dict(zip(variants, bounds_for(list(variants.values()), a.bound), strict=True))
    plan = _Plan(a, [r.label for r in runs], {r.label: r.spec for r in runs}, policies, variants,
                 bounds, settings)
    if a.resume:  # each folder continues its own fit only, all checked before any is written
        for label, i in product(plan.labels, [None] if a.folds is None else range(a.folds)):
            check_resume_context(plan.folder(label, i), ("fit.json", "checkpoint.json"),
                                 plan.context(label, i))
    return plan, data


def fit(job: FitJob) -> dict[str, Any]:
    """Fit every run of ``job`` on all the data (``folds`` None) or per fold; the summary."""
    plan, data = _plan(job)
    summary: dict[str, Any] = {"runs": {k: {"spec": plan.specs[k], "variant": plan.variants[k]}
                                        for k in plan.labels}}
    if job.folds is None:
        scores = {}
        for label in plan.labels:
            res = plan.fit(label, data, None)
            scores[label] = res.nll
            summary["runs"][label].update(best=res.best, nll=res.nll)
        summary["ranking"] = ranking(scores)
        if len(plan.labels) > 1:
            write_json(Path(job.out) / "summary.json", summary)
        return summary
    return cross_validate(plan, data, summary)


def cross_validate(plan: _Plan, data: Any, summary: dict[str, Any]) -> dict[str, Any]:
    """Per fold every run fitted on the other folds and scored on this one; folds.json/md."""
    a = plan.job
    assert a.folds is not None
    if not 2 <= a.folds <= len(data.pairs):
        raise FitError(f"--folds must be in [2, {len(data.pairs)}] (pairs in {a.data}), got {a.folds}")
    per_fold = []
    for i, fold in enumerate(kfold_pairs(data, a.folds, seed=a.fold_seed)):
        train, test = subset(data, fold.train), subset(data, fold.test)
        for name, part in (("training", train), ("validation", test)):
            if not segments(part, a.segment):
                raise FitError(f"{a.data}: fold {i} has no usable {a.segment} s segment in its "
                               f"{name} part; use fewer --folds")
        entry: dict[str, Any] = {"fold": i, "test_pairs": [p.pair_id for p in fold.test],
                                 "train": {}, "test": {}}
        for label in plan.labels:
            res = plan.fit(label, train, i)
            score = make_objective(plan.policies[label], test, a.repeats, a.seed, a.segment, a.objective)
            entry["train"][label] = res.nll
            entry["test"][label] = float(score(dict(res.best)))
            entry.setdefault("best", {})[label] = res.best
        entry["ranking"] = ranking(entry["test"])
        per_fold.append(entry)
    s = fold_summary([f["test"] for f in per_fold])
    for label in plan.labels:
        summary["runs"][label].update(test_nll_mean=s.mean[label], test_nll_sd=s.sd[label],
                                      test_nll=[f["test"][label] for f in per_fold])
    summary["folds"] = per_fold
    summary["ranking"] = s.ranking
    summary["rankings_agree"] = s.rankings_agree
    write_json(Path(a.out) / "folds.json", summary)
    atomic_write_text(Path(a.out) / "folds.md", folds_table(summary))
    return summary
