"""A study's ``DIR/REPORT.md``: the text and tables of its results (``fitting.study.results``).

Why a module of its own: the markdown only lays out what results.json holds (Table 2 beside
the paper's Leeds values, the findings, per-feature and outcome tables, the K-fold check,
the fitted populations, every ``--eval-data`` set, the training runs, the figures) and says
what is missing and why; it computes nothing, so the report and results.json never differ.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fitting.study.profiles import StudySettings
from fitting.study.results import CONVERGED, PAPER_LEEDS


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


def hr_lines(h: Mapping[str, Any]) -> list[str]:
    """REPORT.md's section on the human regulariser: the sweep's curve, lambda*, where the
    variant turns into BC, and each ``_hr`` model beside its plain variant."""
    sw = h.get("sweep")
    bc = h.get("bc")
    L = ["## Human regulariser (issue 32)", "",
         f"The `_hr` models are their variant trained with the human regulariser towards "
         f"{'each seed' + chr(39) + 's own BC (`bc-sS`)' if bc is None else '`' + bc['path'] + '`'}, "
         f"one weight lambda for all of them, chosen on {h['sweep_variant']} (seed "
         f"{(sw or {}).get('seed', 'n/a')}) from {', '.join(f'{x:g}' for x in h['lambdas'])}.", ""]
    if not sw:
        return L + ["**The sweep did not finish**: no lambda was chosen and no `_hr` model was trained."]
    L += [f"Chosen: **lambda* = {sw['chosen']:g}** ({sw['rule']}).", "",
          "| lambda | " + " | ".join(f"fold {f}" for f in sw["folds"]) + " | mean ± sd | share of the gap "
          "to BC closed | collision rate (validation rollouts) | final training success |",
          "|---|" + "---|" * (len(sw["folds"]) + 4)]
    for r in sw["rows"]:
        sd = "" if r["sd"] is None else f" ± {_f(r['sd'])}"
        mark = " **(chosen)**" if r["lambda"] == sw["chosen"] else ""
        L.append(f"| {r['lambda']:g}{mark} | " + " | ".join(_f(v) for v in r["validation_nll"]) +
                 f" | {_f(r['mean'])}{sd} | {_f(r['gap_to_bc_closed'])} | {_f(r['collision_rate'])} | "
                 + (", ".join(_f(x) for x in r["final_success"]) or "n/a") + " |")
    L.append("| BC | " + " | ".join(_f(v) for v in sw["BC"]["validation_nll"]) +
             f" | {_f(sw['BC']['mean'])} | 1.00 | | |")
    like = sw["bc_like_from"]
    L += ["", "Validation NLL on each fold's validation pairs of the fold's fit (lambda 0: the plain "
          f"{sw['variant']}; lambda > 0: a training towards the fold's BC, fitted on the fold's "
          "training pairs). "
          f"A lambda turns {sw['variant']} into BC here once its mean is within {sw['bc_margin']:.0%} of the "
          f"lambda 0 model's distance to BC (share of the gap closed >= {1 - sw['bc_margin']:.2f}): "
          + (f"**from lambda {like:g} on**." if like is not None else "**no swept lambda does**.")]
    if h.get("vs_plain"):
        L += ["", "| model | plain | NLL plain / _hr | ADE plain / _hr | FDE plain / _hr "
              "| fold mean plain / _hr |", "|---|---|---|---|---|---|"]
        for v, r in h["vs_plain"].items():
            L.append(f"| {v} | {r['base']} | " + " | ".join(f"{_f(r[k][0])} / {_f(r[k][1])}"
                                                          for k in ("NLL", "ADE", "FDE", "cv_mean")) + " |")
        if bc is None:
            L += ["", "The `_hr` models' own fold scores use a regulariser towards the all-pairs BC (it "
                  "saw the validation pairs); the leak-free comparison is the sweep's table above."]
    return L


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
    if res.get("hr"):
        L += [""] + hr_lines(res["hr"])
    if res.get("training"):
        L += [""] + training_lines(res["training"], st)
    L += ["", "## Figures", ""] + [f"![{f}](figures/{f})" for f in figs]
    tot = state.get("summary", {})
    L += ["", f"Tasks: {tot.get('done', 0)} run now, {tot.get('reused', 0)} reused; timings in study.json."]
    return "\n".join(L) + "\n"
