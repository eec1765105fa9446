"""The human regulariser in the study (issue 32): the ``_hr`` model names, the sweep's task
ids, and the choice of its weight from the validation folds (pure: no I/O, no Ray).

Why a module of its own: the plan (``fitting.study.plan``), the tasks (``fitting.study.tasks``)
and the report (``fitting.study.results``, ``fitting.study.report_md``) must agree on what a
``VMC_hr`` is, what the sweep's tasks are called and how lambda* is picked; kept here, the
rule is one function with its tests (``tests/test_study_hr.py``), not four copies.

The sweep (docs/study.md "Human regulariser"): on one variant and the study's first seed,
per fold and lambda > 0, a training regularised towards the fold's BC, a fit on the fold's
training pairs and the validation NLL on its validation pairs; lambda = 0 is the plain
variant's own training and fold fits. lambda* = the lambda of lowest mean validation NLL
over the folds, a tie going to the smaller lambda.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

HR = "_hr"
"""Suffix of a regularised model: ``VMC_hr`` is VMC trained with the human regulariser."""
SWEEP = "hr-sweep"
"""Task id (and kind) of the pick: its folder holds ``sweep.json``."""
SWEEP_JSON = "sweep.json"
CHOSEN = "chosen by hr-sweep"
"""What a ``_hr`` training's settings say for hr_lambda: read from sweep.json at run time."""
BC_NAME = "BC"  # the fold BC's name among a sweep score's models (as in the cv tasks)
BC_MARGIN = 0.1
"""A lambda "turns the variant into BC" once its mean validation NLL is within this share of
the lambda = 0 model's distance to BC (it closed at least 90 % of the gap)."""
PICK_RULE = ("lambda* = the lambda of lowest mean validation NLL over the folds (a non-finite "
             "score counts as +inf); a tie goes to the smaller lambda")


def is_hr(name: str) -> bool:
    return name.endswith(HR)


def base_variant(name: str) -> str:
    """The variant a model name trains: ``VMC_hr`` -> ``VMC``; a plain name is its own."""
    return name[: -len(HR)] if is_hr(name) else name


def lam_key(lam: float) -> str:
    """A weight as it appears in task ids and in the sweep scores' model names."""
    return f"{float(lam):g}"


def train_id(variant: str, lam: float, seed: int, fold: int | None) -> str:
    """A sweep training: per fold (its fold's BC), or one for all folds (``--hr-bc``)."""
    return f"train-{variant}-hr{lam_key(lam)}-s{seed}" + ("" if fold is None else f"-f{fold}")


def fit_id(variant: str, lam: float, seed: int, fold: int) -> str:
    return f"fit-{variant}-hr{lam_key(lam)}-s{seed}-f{fold}"


def cv_id(seed: int, fold: int) -> str:
    return f"{SWEEP}-cv-s{seed}-f{fold}"


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def _mean(vals: Sequence[float | None]) -> float | None:
    ok = [v for v in vals if v is not None]
    return sum(ok) / len(ok) if ok and len(ok) == len(vals) else None


def _sd(vals: Sequence[float | None]) -> float | None:
    m = _mean(vals)
    if m is None or len(vals) < 2:
        return None
    return math.sqrt(sum((v - m) ** 2 for v in vals if v is not None) / (len(vals) - 1))


def pick(rows: Sequence[Mapping[str, Any]]) -> float:
    """lambda* of the curve's rows (each with ``lambda`` and ``mean``): :data:`PICK_RULE`."""
    if not rows:
        raise ValueError("the sweep has no lambda to pick from")

    def key(r: Mapping[str, Any]) -> tuple[float, float]:
        m = _finite(r["mean"])
        return (math.inf if m is None else m, float(r["lambda"]))

    return float(min(rows, key=key)["lambda"])


def sweep_curve(variant: str, seed: int, lambdas: Sequence[float], scores: Sequence[Mapping[str, Any]],
                success: Mapping[str, Sequence[float | None]]) -> dict[str, Any]:
    """The sweep's document (sweep.json): per lambda the validation NLL of every fold, its mean
    and sd over the folds, the validation rollouts' collision rate (mean over folds) and the
    final evaluation success of the trainings behind it; BC's validation NLL on the same
    folds; lambda*; the smallest lambda > 0 within :data:`BC_MARGIN` of BC.

    ``scores``: one ``fitting.study.tasks.cv_score_task`` document per fold, with models
    ``lam_key(lambda)`` and ``BC``; ``success``: per ``lam_key``, each training's final success."""
    docs = sorted(scores, key=lambda d: int(d["fold"]))
    bc = [_finite(d["validation_nll"][BC_NAME]) for d in docs]
    rows: list[dict[str, Any]] = []
    for lam in sorted(float(x) for x in lambdas):
        k = lam_key(lam)
        per = [_finite(d["validation_nll"][k]) for d in docs]
        coll = [_finite((d.get("collision_rate") or {}).get(k)) for d in docs]
        succ = [_finite(v) for v in success.get(k, [])]
        rows.append({"lambda": lam, "validation_nll": per, "mean": _mean(per), "sd": _sd(per),
                     "collision_rate": _mean(coll), "final_success": succ,
                     "final_success_mean": _mean(succ) if succ else None})
    bc_mean = _mean(bc)
    ref = rows[0]["mean"] if rows and rows[0]["lambda"] == 0 else None
    gap = ref - bc_mean if ref is not None and bc_mean is not None else None
    bc_like = None
    for r in rows:
        closed = (ref - r["mean"]) / gap if gap and gap > 0 and r["mean"] is not None else None
        r["gap_to_bc_closed"] = closed
        if bc_like is None and r["lambda"] > 0 and closed is not None and closed >= 1 - BC_MARGIN:
            bc_like = r["lambda"]
    return {"variant": variant, "seed": seed, "folds": [int(d["fold"]) for d in docs],
            "lambdas": [r["lambda"] for r in rows], "rows": rows,
            "BC": {"validation_nll": bc, "mean": bc_mean}, "chosen": pick(rows), "rule": PICK_RULE,
            "bc_like_from": bc_like, "bc_margin": BC_MARGIN}
