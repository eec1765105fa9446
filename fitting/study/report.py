"""``DIR/results.json``, ``DIR/REPORT.md`` and ``DIR/figures/`` of a study, written from
its task outputs only (also ``--report-only``).

Why a module of its own: which finished tasks a report is made from (those done or
reused, and with ``--report-only`` those whole on disk), reading their documents, copying
their figures and writing the files atomically is one job; the numbers are
``fitting.study.results``'s and the markdown ``fitting.study.report_md``'s.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fitting.study.plan import MAIN, Task
from fitting.study.profiles import StudySettings
from fitting.study.report_md import report_markdown
from fitting.study.results import (
    PAPER_LEEDS,
    cv_folds,
    findings,
    hr_results,
    model_table,
    read_task_doc,
    strict_json,
    training_table,
)
from pedmujoco.tools.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

EVAL_FIGURES = ("distributions.png", "distributions_all.png", "trajectories.png", "speed_profiles.png",
                "gaze.png", "target_accel.png", "site_trajectories.png", "gaze_arrows.png")


def write_report(out: Path, st: StudySettings, tasks: Sequence[Task], state: Mapping[str, Any]) -> None:
    """results.json, REPORT.md and figures/ from whatever tasks finished."""
    # matplotlib and the evaluator stack (torch) only when a report is written
    from fitting.study.figures import reward_curves

    tdir = out / "tasks"
    ok = {k for k, r in state["tasks"].items() if r["status"] in ("done", "reused")}
    incomplete = sorted(set(state["tasks"]) - ok)
    sets: dict[str, dict[str, Any]] = {}
    for name in (MAIN, *(e[0] for e in st.eval_data)):
        read = {s: read_task_doc(tdir / f"evaluate-{name}-s{s}" / "table.json") for s in st.seeds
                if f"evaluate-{name}-s{s}" in ok}
        tables = [t for t in read.values() if t]  # a seed per table that exists and parses
        seeds = [s for s, t in read.items() if t]
        sets[name] = {"models": model_table(tables, seeds),
                      "real_outcomes": tables[0]["real_outcomes"] if tables else {}}
    cv: dict[int, list[dict[str, Any]]] = {}
    for f in range(st.folds):
        for s in st.seeds:
            d = read_task_doc(tdir / f"cv-s{s}-f{f}" / "scores.json") if f"cv-s{s}-f{f}" in ok else None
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
    if st.hr:  # only with _hr models: the results.json of a study without them is as before
        res["hr"] = hr_results(tdir, st, ok, main["models"], folds)
    res = strict_json(res)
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
