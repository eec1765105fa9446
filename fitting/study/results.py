"""The numbers of a study's ``DIR/results.json``, from its task outputs only.

Why a module of its own: what the study found (Table 2, the K-fold check, the findings,
the training runs) is computed once here; ``fitting.study.report`` writes it and
``fitting.study.report_md`` lays it out, neither computes anything.

Per model (replay, BC, each variant): Table 2 (NLL, ADE, FDE) as mean ± sample sd over
the seeds' evaluations (sd null with one seed), per-feature NLL and KS, outcome shares
and agreement, the reverse view, the fitted populations per seed; the K-fold table
(validation NLL per fold = mean over seeds, ranking per fold, agreement); the same for
every ``--eval-data`` set; the paper's Leeds values beside Table 2 (another data set);
and which of the paper's findings hold here. No wall-clock figure goes into
results.json, so two runs of the same study give identical files.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fitting.measures.folds import fold_summary
from fitting.study import hr_sweep as hr
from fitting.study.plan import BC
from fitting.study.profiles import StudySettings
from pedmujoco.task.variants import VARIANTS

#: The paper's Table 2 (Leeds data, another site and data set than the study's).
PAPER_LEEDS = {"NLL": {"BC": 3.92, "NC": 3.57, "VC": 3.28, "MC": 3.19, "VMC": 2.42},
               "ADE": {"BC": 5.92, "NC": 5.17, "VC": 4.60, "MC": 5.61, "VMC": 2.87},
               "FDE": {"BC": 11.54, "NC": 11.79, "VC": 11.36, "MC": 9.41, "VMC": 5.41}}
INTERACTIONS = ("vehicle_first", "ped_first_yield", "ped_first_no_yield")


def strict_json(x: Any) -> Any:
    """NaN/inf -> None (strict JSON, and None == None where NaN != NaN)."""
    if isinstance(x, dict):
        return {k: strict_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [strict_json(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _ms(vals: Sequence[float]) -> tuple[float, float | None]:
    a = np.array([v for v in vals if v is not None], dtype=float)
    if len(a) == 0:
        return math.nan, None
    return float(a.mean()), (float(a.std(ddof=1)) if len(a) > 1 else None)


def read_task_doc(path: Path) -> dict[str, Any] | None:
    """A task's output document, or None when it is missing or unreadable (the driver
    names such files and runs their task again; the report then leaves them out)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return doc if isinstance(doc, dict) else None


def _own_params(pop: Mapping[str, float] | None, variant: str) -> dict[str, float]:
    """The population values of the parameters ``variant`` has (the fitted ones); the
    evaluator stores all eight, the rest at the midpoint, unused by the model."""
    if not pop or variant not in VARIANTS:
        return {}
    names = VARIANTS[variant].params
    return {k: v for k, v in pop.items() if k.split("_", 1)[1] in names}


def model_table(tables: Sequence[Mapping[str, Any]], seeds: Sequence[int]) -> dict[str, Any]:
    """Aggregate ``fitting.evaluate`` table.json documents (one per seed) per model."""
    names = list(tables[0]["models"]) if tables else []
    out: dict[str, Any] = {}
    for n in names:
        rows = [t["models"][n] for t in tables]
        e: dict[str, Any] = {}
        for k in ("NLL", "ADE", "FDE"):
            e[k], e[f"{k}_sd"] = _ms([r[k] for r in rows])
        if all("bounded_NLL" in r for r in rows):  # fitting.evaluate's bounded forward NLL
            e["bounded_NLL"], e["bounded_NLL_sd"] = _ms([r["bounded_NLL"] for r in rows])
        e["agreement"], e["agreement_sd"] = _ms([r["outcomes"]["agreement"] for r in rows])
        e["outcomes"] = {o: _ms([r["outcomes"][o] for r in rows])[0] for o in rows[0]["outcomes"]}
        e["features"] = {f: {k: _ms([r["features"][f][k] for r in rows])[0]
                             for k in ("NLL", "bounded_NLL", "KS") if k in rows[0]["features"][f]}
                         for f in rows[0]["features"]}
        e["reverse"] = {"NLL": _ms([r["reverse"]["NLL"] for r in rows])[0],
                        "features": {f: _ms([r["reverse"]["features"][f] for r in rows])[0]
                                     for f in rows[0]["reverse"]["features"]}}
        e["population"] = {f"seed{s}": _own_params(r["population"], r["variant"])
                           for s, r in zip(seeds, rows, strict=True)}
        e["variant"] = rows[0]["variant"]
        out[n] = e
    return out


def cv_folds(cv: Mapping[int, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """Validation NLL per fold and model (mean over seeds), mean ± sd over folds, rankings
    (``fitting.optimise.folds.fold_summary``, the fitter's own summary)."""
    per_fold = []
    for f in sorted(cv):
        docs = cv[f]
        models = list(docs[0]["validation_nll"])
        v = {m: _ms([d["validation_nll"][m] for d in docs])[0] for m in models}
        per_fold.append({"fold": f, "validation_nll": v, "ranking": [], "test_pairs": docs[0]["test_pairs"]})
    if not per_fold:
        return {"per_fold": [], "mean": {}, "sd": {}, "ranking": [], "rankings_agree": None}
    s = fold_summary([p["validation_nll"] for p in per_fold])
    for p, ranking in zip(per_fold, s.fold_rankings, strict=True):
        p["ranking"] = ranking
    return {"per_fold": per_fold, "mean": s.mean, "sd": s.sd, "ranking": s.ranking,
            "rankings_agree": s.rankings_agree}


def findings(models: Mapping[str, Any], folds: Mapping[str, Any], real: Mapping[str, float]) -> list[dict]:
    """The paper's claims, each with whether it holds on this data and by how much."""
    # the paper's claims are about its variants and BC: the _hr models are this study's ablation
    cand = {n: m for n, m in models.items() if n != "replay" and not hr.is_hr(n)}
    out: list[dict[str, Any]] = []
    if "VMC" not in cand:
        return out
    for k in ("NLL", "ADE", "FDE"):
        best = min(cand, key=lambda n: (cand[n][k], n))
        others = [cand[n][k] for n in cand if n != "VMC"]
        margin = (min(others) - cand["VMC"][k]) if others else math.nan
        out.append({"finding": f"VMC has the lowest {k}", "holds": best == "VMC",
                    "detail": f"VMC {cand['VMC'][k]:.3f}, best {best} {cand[best][k]:.3f}; VMC's margin "
                              f"to the best other model {margin:+.3f} (positive: VMC better)"})
    if BC in cand:
        d = {k: cand[BC][k] - cand["VMC"][k] for k in ("NLL", "ADE", "FDE")}
        out.append({"finding": "VMC is better than BC (NLL, ADE and FDE)",
                    "holds": all(v > 0 for v in d.values()),
                    "detail": ", ".join(f"BC - VMC {k} {v:+.3f}" for k, v in d.items())})
    present = [o for o in INTERACTIONS if real.get(o, 0) > 0]
    repro = {n: all(m["outcomes"].get(o, 0) > 0 for o in present) for n, m in cand.items()}
    out.append({"finding": "only VMC reproduces " + ", ".join(present) + " (of the real outcomes)",
                "holds": repro["VMC"] and not any(v for n, v in repro.items() if n != "VMC"),
                "detail": "models producing every one: "
                          + (", ".join(n for n, v in repro.items() if v) or "none")})
    if folds.get("per_fold"):
        full = sorted(cand, key=lambda n: (cand[n]["NLL"], n))
        keep = lambda r: [n for n in r if n in cand]  # noqa: E731 - the same list without _hr models
        per, by_mean = [keep(p["ranking"]) for p in folds["per_fold"]], keep(folds["ranking"])
        out.append({"finding": "the ranking is stable across folds (and equals the full-data ranking)",
                    "holds": all(r == by_mean for r in per) and by_mean == full,
                    "detail": f"fold rankings {per}; full data {full}"})
    return out


CONVERGED = 0.9
"""A run whose last evaluation success is below this is marked unconverged in the report."""


def training_table(tdir: Path, st: StudySettings, ok: set[str]) -> dict[str, Any]:
    """Per training run: env steps, why it stopped and its last evaluation's success rate
    (eval.csv), so the report says which comparisons are between unconverged policies."""
    out: dict[str, Any] = {}
    for v in st.variants:
        for seed in st.seeds:
            tid = f"train-{v}-s{seed}"
            if tid not in ok:
                continue
            doc = read_task_doc(tdir / tid / "task.json") or {}
            try:
                with open(tdir / tid / "eval.csv", newline="") as f:
                    rows = list(csv.DictReader(f))
            except OSError:
                rows = []
            success = float(rows[-1]["success_rate"]) if rows else None
            result = doc.get("result") or {}
            out[tid] = {"variant": v, "seed": seed, "env_steps": result.get("env_steps"),
                        "stop": result.get("stop"), "final_success": success,
                        "converged": success is not None and success >= CONVERGED}
    return out


def hr_results(tdir: Path, st: StudySettings, ok: set[str], models: Mapping[str, Any],
               folds: Mapping[str, Any]) -> dict[str, Any]:
    """The human regulariser's part of results.json: the sweep's document (its curve, lambda*,
    where it turns into BC; None until the sweep finished) and each ``_hr`` model beside its
    plain variant (Table 2's NLL, ADE, FDE and the folds' mean validation NLL)."""
    sweep = read_task_doc(tdir / hr.SWEEP / hr.SWEEP_JSON) if hr.SWEEP in ok else None
    vs = {}
    for v in (v for v in st.variants if hr.is_hr(v)):
        b = hr.base_variant(v)
        row: dict[str, Any] = {"base": b}
        for k in ("NLL", "ADE", "FDE"):
            row[k] = [models.get(b, {}).get(k), models.get(v, {}).get(k)]
        row["cv_mean"] = [folds.get("mean", {}).get(b), folds.get("mean", {}).get(v)]
        vs[v] = row
    return {"lambdas": list(st.hr["lambdas"]), "sweep_variant": st.hr["sweep_variant"],
            "bc": st.hr.get("bc"), "sweep": sweep, "chosen": (sweep or {}).get("chosen"), "vs_plain": vs}
