"""The per-fold summary of a K-fold check: mean ± sd of the validation scores per model, the
ranking of every fold and by mean (the fitter's folds.json/md and the study's report).

Why apart: both computed it once each (issue 29); it needs numpy only, so the study's
report imports it without the fitter's torch and skopt.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def ranking(scores: Mapping[str, float]) -> list[str]:
    """Models by score, lowest first (ties by name)."""
    return sorted(scores, key=lambda k: (scores[k], k))


@dataclass(frozen=True)
class FoldSummary:
    """Validation scores over folds: mean and sd (ddof 1; None with one fold) per model, the
    ranking of every fold and by mean, and whether they agree."""

    mean: dict[str, float]
    sd: dict[str, float | None]
    fold_rankings: list[list[str]]
    ranking: list[str]
    rankings_agree: bool


def fold_summary(scores: Sequence[Mapping[str, float]]) -> FoldSummary:
    """The per-fold summary of ``scores`` (one ``{model: validation NLL}`` per fold)."""
    models = list(scores[0])
    mean: dict[str, float] = {}
    sd: dict[str, float | None] = {}
    for m in models:
        v = np.array([s[m] for s in scores], dtype=float)
        mean[m], sd[m] = float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else None)
    rankings = [ranking(s) for s in scores]
    by_mean = ranking(mean)
    return FoldSummary(mean, sd, rankings, by_mean, all(r == by_mean for r in rankings))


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
