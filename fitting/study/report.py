"""``DIR/results.json`` and ``DIR/REPORT.md`` of a study, from its task outputs only.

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
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fitting.measures.folds import fold_summary
from fitting.study.plan import BC, MAIN, Task
from fitting.study.profiles import StudySettings
from pedmujoco.task.variants import VARIANTS
from pedmujoco.tools.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

#: The paper's Table 2 (Leeds data, another site and data set than the study's).
PAPER_LEEDS = {"NLL": {"BC": 3.92, "NC": 3.57, "VC": 3.28, "MC": 3.19, "VMC": 2.42},
               "ADE": {"BC": 5.92, "NC": 5.17, "VC": 4.60, "MC": 5.61, "VMC": 2.87},
               "FDE": {"BC": 11.54, "NC": 11.79, "VC": 11.36, "MC": 9.41, "VMC": 5.41}}
INTERACTIONS = ("vehicle_first", "ped_first_yield", "ped_first_no_yield")
EVAL_FIGURES = ("distributions.png", "distributions_all.png", "trajectories.png", "speed_profiles.png",
                "gaze.png", "target_accel.png", "site_trajectories.png", "gaze_arrows.png")


def _clean(x: Any) -> Any:
    """NaN/inf -> None (strict JSON, and None == None where NaN != NaN)."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _ms(vals: Sequence[float]) -> tuple[float, float | None]:
    a = np.array([v for v in vals if v is not None], dtype=float)
    if len(a) == 0:
        return math.nan, None
    return float(a.mean()), (float(a.std(ddof=1)) if len(a) > 1 else None)


def _read(path: Path) -> dict[str, Any] | None:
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
    cand = {n: m for n, m in models.items() if n != "replay"}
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
        out.append({"finding": "the ranking is stable across folds (and equals the full-data ranking)",
                    "holds": bool(folds["rankings_agree"]) and folds["ranking"] == full,
                    "detail": f"fold rankings {[p['ranking'] for p in folds['per_fold']]}; full data {full}"})
    return out


def _f(v: Any) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.2f}"


def _pm(m: Mapping[str, Any], k: str) -> str:
    return _f(m[k]) + ("" if m.get(f"{k}_sd") is None else f" ± {_f(m[f'{k}_sd'])}")


def incomplete_line(incomplete: Sequence[str], state: Mapping[str, Any]) -> str:
    """What is missing, by why: failed, skipped (a dependency did not finish), and not
    finished (interrupted, never started, or gone from disk), which a re-run of the same
    command continues. Calling them all "failed or skipped" sent users hunting for errors
    an interrupted study never had."""
    groups: dict[str, list[str]] = {"failed": [], "skipped": [], "other": []}
    for tid in incomplete:
        status = state["tasks"].get(tid, {}).get("status")
        groups[status if status in ("failed", "skipped") else "other"].append(tid)
    parts = []
    if groups["failed"]:
        parts.append(f"failed: {', '.join(groups['failed'])} (errors in study.json)")
    if groups["skipped"]:
        parts.append(f"skipped because a task they need did not finish: {', '.join(groups['skipped'])}")
    if groups["other"]:
        parts.append("not finished (interrupted, not started yet, or missing): "
                     f"{', '.join(groups['other'])}; running the same `python -m fitting.study` "
                     "command again continues them")
    return "**Incomplete:** " + "; ".join(parts) + "."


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
            doc = _read(tdir / tid / "task.json") or {}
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


def training_lines(runs: Mapping[str, Any], st: StudySettings) -> list[str]:
    """REPORT.md's table of the training runs."""
    cap = st.train.get("steps")
    target = st.train.get("stop_success", 0)
    L = ["## Training runs", "",
         f"Each run stops once an evaluation's success rate reaches {target} (0 = never), {cap} env "
         f"steps at most; a run whose last evaluation is below {CONVERGED} is marked **unconverged**: "
         "comparisons with it are between policies that had not learnt the task.", "",
         "| run | env steps | stopped by | final success | |", "|---|---|---|---|---|"]
    for tid, r in runs.items():
        mark = "" if r["converged"] else "**unconverged**"
        L.append(f"| {tid} | {r['env_steps']} | {r['stop']} | {_f(r['final_success'])} | {mark} |")
    return L + [""]


def report_markdown(st: StudySettings, res: Mapping[str, Any], state: Mapping[str, Any],
                    figs: Sequence[str]) -> str:
    models = res["models"]
    names = list(models)
    head = "| | " + " | ".join(names) + " |\n|---|" + "---|" * len(names)
    L = [f"# Study on {Path(st.data).name}", "",
         f"Profile `{st.profile}`: variants {', '.join(st.variants)}, seeds {list(st.seeds)}, "
         f"{st.folds} folds, "
         f"BO {st.iters} evaluations ({st.initial} random), {st.repeats} rollouts per 2 s segment, "
         f"{st.eval_repeats} per pair in the evaluation; training {st.train}.", ""]
    if res["incomplete"]:
        L += [incomplete_line(res["incomplete"], state), ""]
    L += ["## Table 2: NLL, ADE, FDE (mean ± sd over seeds)", "", head]
    for k, lab in (("NLL", "NLL"), ("ADE", "ADE (m)"), ("FDE", "FDE (m)")):
        L.append(f"| {lab} | " + " | ".join(_pm(models[n], k) for n in names) + " |")
    if all("bounded_NLL" in models[n] for n in names):
        L.append("| bounded NLL | " + " | ".join(_pm(models[n], "bounded_NLL") for n in names) + " |")
        L += ["", "NLL is the paper's forward KDE NLL (the table's and the findings' measure); the bounded "
              "NLL floors each feature's density 3 bandwidths past the real data's extremes "
              "(docs/fitting.md), so no single far sample decides it."]
    L += ["", "The paper's values, **Leeds data set (another site and data set; not comparable in "
          "absolute terms, only in ranking)**:", "", "| | " + " | ".join(PAPER_LEEDS["NLL"]) + " |",
          "|---|" + "---|" * len(PAPER_LEEDS["NLL"])]
    for k in ("NLL", "ADE", "FDE"):
        L.append(f"| {k} | " + " | ".join(f"{v:.2f}" for v in PAPER_LEEDS[k].values()) + " |")
    L += ["", "## Which of the paper's findings hold on this data", ""]
    for fnd in res["findings"]:
        L.append(f"- **{'holds' if fnd['holds'] else 'does not hold'}**: {fnd['finding']} ({fnd['detail']})")
    feats = list(next(iter(models.values()))["features"]) if models else []
    L += ["", "## Per-feature NLL / bounded NLL / KS (mean over seeds)", "", head]
    for f in feats:
        L.append(f"| {f} | " + " | ".join(" / ".join(_f(models[n]["features"][f].get(k))
                                                     for k in ("NLL", "bounded_NLL", "KS"))
                                          for n in names) + " |")
    L += ["", "## Outcomes (share of rollouts) and agreement with the real outcome", "",
          "| | real | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for o in res["real_outcomes"]:
        L.append(f"| {o} | {_f(res['real_outcomes'][o])} | " +
                 " | ".join(_f(models[n]["outcomes"].get(o)) for n in names) + " |")
    L.append("| agreement | 1.00 | " + " | ".join(_pm(models[n], "agreement") for n in names) + " |")
    L += ["", "## Reverse (Waymo-style) view: real values under the model's histograms", "", head,
          "| composite NLL | " + " | ".join(_f(models[n]["reverse"]["NLL"]) for n in names) + " |"]
    fo = res["folds"]
    if fo["per_fold"]:
        ms = list(fo["mean"])
        L += ["", f"## {st.folds}-fold check: validation NLL (2 s segments, fitted on the other folds)", "",
              "| model | " + " | ".join(f"fold {p['fold']}" for p in fo["per_fold"]) + " | mean ± sd |",
              "|---|" + "---|" * (len(fo["per_fold"]) + 1)]
        for m in ms:
            sd = fo["sd"][m]
            L.append(f"| {m} | " + " | ".join(_f(p["validation_nll"][m]) for p in fo["per_fold"]) +
                     f" | {_f(fo['mean'][m])}{'' if sd is None else ' ± ' + _f(sd)} |")
        L.append("")
        for p in fo["per_fold"]:
            L.append(f"- fold {p['fold']} ranking: {' < '.join(p['ranking'])}")
        L.append(f"- ranking by mean: {' < '.join(fo['ranking'])} "
                 f"({'every fold agrees' if fo['rankings_agree'] else 'folds disagree'})")
    L += ["", "## Fitted populations", ""]
    for n in names:
        for seed, pop in models[n]["population"].items():
            if pop:
                L.append(f"- {n} {seed}: " + ", ".join(f"{k} {v:.4g}" for k, v in pop.items()))
    for name, ed in res["eval_data"].items():
        em = ed["models"]
        en = list(em)
        L += ["", f"## Evaluation on `{name}` (models fitted on {Path(st.data).name})", "",
              "| | " + " | ".join(en) + " |", "|---|" + "---|" * len(en)]
        for k in ("NLL", "ADE", "FDE"):
            L.append(f"| {k} | " + " | ".join(_pm(em[n], k) for n in en) + " |")
        L.append("| agreement | " + " | ".join(_pm(em[n], "agreement") for n in en) + " |")
    if res.get("training"):
        L += [""] + training_lines(res["training"], st)
    L += ["", "## Figures", ""] + [f"![{f}](figures/{f})" for f in figs]
    tot = state.get("summary", {})
    L += ["", f"Tasks: {tot.get('done', 0)} run now, {tot.get('reused', 0)} reused; timings in study.json."]
    return "\n".join(L) + "\n"


def write_report(out: Path, st: StudySettings, tasks: Sequence[Task], state: Mapping[str, Any]) -> None:
    """results.json, REPORT.md and figures/ from whatever tasks finished."""
    # matplotlib and the evaluator stack (torch) only when a report is written
    from fitting.study.figures import reward_curves

    tdir = out / "tasks"
    ok = {k for k, r in state["tasks"].items() if r["status"] in ("done", "reused")}
    incomplete = sorted(set(state["tasks"]) - ok)
    sets: dict[str, dict[str, Any]] = {}
    for name in (MAIN, *(e[0] for e in st.eval_data)):
        read = {s: _read(tdir / f"evaluate-{name}-s{s}" / "table.json") for s in st.seeds
                if f"evaluate-{name}-s{s}" in ok}
        tables = [t for t in read.values() if t]  # a seed per table that exists and parses
        seeds = [s for s, t in read.items() if t]
        sets[name] = {"models": model_table(tables, seeds),
                      "real_outcomes": tables[0]["real_outcomes"] if tables else {}}
    cv: dict[int, list[dict[str, Any]]] = {}
    for f in range(st.folds):
        for s in st.seeds:
            d = _read(tdir / f"cv-s{s}-f{f}" / "scores.json") if f"cv-s{s}-f{f}" in ok else None
            if d:
                cv.setdefault(f, []).append(d)
    folds = cv_folds(cv)
    main = sets.pop(MAIN)
    res = {"models": main["models"], "real_outcomes": main["real_outcomes"], "folds": folds,
           "eval_data": {n: {"models": v["models"], "real_outcomes": v["real_outcomes"]}
                         for n, v in sets.items()},
           "paper_leeds": {"data_set": "Leeds (the paper's Table 2): another data set", **PAPER_LEEDS},
           "findings": findings(main["models"], folds, main["real_outcomes"]),
           "incomplete": incomplete, "settings": st.to_dict(),
           "training": training_table(tdir, st, ok)}
    res = _clean(res)
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    figs = []
    runs = {v: [tdir / f"train-{v}-s{s}" / "progress.csv" for s in st.seeds if f"train-{v}-s{s}" in ok]
            for v in st.variants}
    if any(runs.values()):
        reward_curves(runs, figdir / "reward_curves.png")
        figs.append("reward_curves.png")
    first = next((s for s in st.seeds if f"evaluate-{MAIN}-s{s}" in ok), None)
    if first is not None:
        edir = tdir / f"evaluate-{MAIN}-s{first}"
        # the main figures first, then every other one fitting.evaluate drew (per model)
        rest = sorted(p.name for p in edir.glob("*.png") if p.name not in EVAL_FIGURES)
        for name in (*EVAL_FIGURES, *rest):
            if (edir / name).is_file():
                atomic_write_bytes(figdir / name, (edir / name).read_bytes())
                figs.append(name)
    atomic_write_json(out / "results.json", res)
    atomic_write_text(out / "REPORT.md", report_markdown(st, res, state, figs))


def report_only(out: Path, st: StudySettings, tasks: Sequence[Task], old: Mapping[str, Any]) -> int:
    """``--report-only``: REPORT.md, results.json and figures/ from the tasks whole on disk;
    study.json is left as it is. A task it calls finished that is gone or damaged is
    reported as not finished, named on stderr, and the exit code is 1 (it once ended in
    ``zip() argument 2 is shorter``: issue 30, item 10)."""
    from fitting.study import store as study_store  # the task folders' layout

    tasks_dir = (out / "tasks").resolve()
    study_store.repair(tasks_dir, [t.id for t in tasks], write=False)
    state: dict[str, Any] = {**old, "tasks": {}}
    missing = []
    for t in tasks:
        rec = dict((old.get("tasks") or {}).get(t.id) or {"status": "pending"})
        if rec.get("status") in ("done", "reused") and study_store.whole(tasks_dir, t.id) is None:
            rec["status"] = "missing"
            missing.append(t.id)
        state["tasks"][t.id] = rec
    write_report(out, st, tasks, state)
    print(f"{out}: report rewritten from the finished tasks: {out / 'REPORT.md'}")
    if missing:
        print(f"note: {len(missing)} task(s) that study.json calls finished are missing or damaged in "
              f"{tasks_dir} (reported as not finished): {', '.join(missing)}; run the command "
              "without --report-only to run them", file=sys.stderr)
    return 1 if missing else 0
