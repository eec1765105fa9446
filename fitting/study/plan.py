"""The study's task graph, from its settings (no Ray, no I/O: a pure function).

Per seed: train(variant, seed) on the data's start states; BC on all pairs and per
fold on the training folds; fit(variant, seed) on all pairs and fit(variant, seed,
fold) on each fold's training pairs; evaluate(data set, seed) of BC and every fitted
variant on ``--data`` and each ``--eval-data`` set; cv(seed, fold): validation NLL of
every variant and BC on the fold. A task's ``deps`` are the ids whose outputs it reads.

With ``_hr`` models (issue 32) the human regulariser's sweep comes first (:func:`sweep_tasks`,
``fitting.study.hr_sweep``): its pick ``hr-sweep`` is a dependency of every ``_hr`` training,
which reads lambda* from it at run time. Without them the plan is the one before the option.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from fitting.study import hr_sweep as hr
from fitting.study.profiles import StudySettings
from training.settings.config import PRESETS, TrainConfig

STAGES = ("train", "bc", "fit", "evaluate", "cv", hr.SWEEP)
PLAIN_STAGES = STAGES[:5]  # counted even when empty (a study without _hr models has no hr-sweep)
BC = "BC"
MAIN = "data"  # the name of --data among the evaluation sets


class Task(NamedTuple):
    id: str
    kind: str  # a key of fitting.study.tasks.TASKS; also the progress stage
    settings: dict[str, Any]
    deps: tuple[str, ...]


def plan(st: StudySettings, tasks_dir: Path, dut_root: str | None = None) -> list[Task]:
    """Every task of the study, dependencies before dependants."""
    t = str(tasks_dir)
    fold_common = {"folds": st.folds, "fold_seed": st.fold_seed}
    out: list[Task] = []
    for seed in st.seeds:
        for v in st.variants:
            out.append(_train(st, t, v, seed))
        bc = {"seed": seed, "data": st.data, "ped_epochs": st.bc_ped_epochs,
              "veh_epochs": st.bc_veh_epochs}
        out.append(Task(f"bc-s{seed}", "bc", {**bc, "fold": None}, ()))
        for f in range(st.folds):
            out.append(Task(f"bc-s{seed}-f{f}", "bc", {**bc, "fold": f, **fold_common}, ()))
        fit = {"seed": seed, "data": st.data, "data_sha256": st.data_sha256, "iters": st.iters,
               "initial": st.initial, "repeats": st.repeats, "segment_s": st.segment_s}
        for v in st.variants:
            run = f"{t}/train-{v}-s{seed}"
            who = {"variant": v} if not hr.is_hr(v) else {"variant": hr.base_variant(v), "model": v}
            out.append(Task(f"fit-{v}-s{seed}", "fit", {**fit, **who, "run": run, "fold": None},
                            (f"train-{v}-s{seed}",)))
            for f in range(st.folds):
                out.append(Task(f"fit-{v}-s{seed}-f{f}", "fit",
                                {**fit, **who, "run": run, "fold": f, **fold_common},
                                (f"train-{v}-s{seed}",)))
        if st.hr and seed == st.seeds[0]:
            out += sweep_tasks(st, t, fit, fold_common)
        models = {BC: {"run": f"{t}/bc-s{seed}", "fit": None}}
        for v in st.variants:
            models[v] = {"run": f"{t}/train-{v}-s{seed}", "fit": f"{t}/fit-{v}-s{seed}/result.json"}
        deps = (f"bc-s{seed}", *(f"fit-{v}-s{seed}" for v in st.variants))
        for name, path, _ in ((MAIN, st.data, st.data_sha256), *st.eval_data):
            out.append(Task(f"evaluate-{name}-s{seed}", "evaluate",
                            {"seed": seed, "data": path, "name": name, "repeats": st.eval_repeats,
                             "models": models, "dut_root": dut_root, "figures": name == MAIN},
                            deps))
        for f in range(st.folds):
            fm = {BC: {"run": f"{t}/bc-s{seed}-f{f}", "fit": None}}
            for v in st.variants:
                fm[v] = {"run": f"{t}/train-{v}-s{seed}", "fit": f"{t}/fit-{v}-s{seed}-f{f}/result.json"}
            out.append(Task(f"cv-s{seed}-f{f}", "cv",
                            {"seed": seed, "data": st.data, "fold": f, **fold_common,
                             "repeats": st.repeats, "segment_s": st.segment_s, "models": fm},
                            (f"bc-s{seed}-f{f}", *(f"fit-{v}-s{seed}-f{f}" for v in st.variants))))
    return _dependencies_first(out)


def _train(st: StudySettings, t: str, v: str, seed: int) -> Task:
    """The training of model ``v``; a ``_hr`` one trains its base variant with the regulariser
    towards the seed's BC (or ``--hr-bc``), its weight the sweep's pick, read at run time."""
    s: dict[str, Any] = {"variant": v, "seed": seed, "data": st.data, "train": dict(st.train)}
    if not hr.is_hr(v):
        return Task(f"train-{v}-s{seed}", "train", s, ())
    own = st.hr.get("bc") is None
    bc = f"{t}/bc-s{seed}" if own else st.hr["bc"]["path"]
    s.update(variant=hr.base_variant(v), hr_lambda=hr.CHOSEN, hr_sweep=f"{t}/{hr.SWEEP}", hr_bc=bc)
    return Task(f"train-{v}-s{seed}", "train", s, (hr.SWEEP, *((f"bc-s{seed}",) if own else ())))


def sweep_tasks(st: StudySettings, t: str, fit: dict[str, Any], fold_common: dict[str, Any]) -> list[Task]:
    """The regulariser's weight swept on ``st.hr["sweep_variant"]`` and the first seed: per
    lambda > 0 and fold a training towards the fold's BC (trained on the fold's training pairs
    only; with ``--hr-bc``, another site's BC, one training per lambda serves every fold) and a
    fit on the fold's training pairs; per fold the validation NLL of every lambda (0: the plain
    variant's own training and fold fit) and of the fold's BC; then the pick."""
    v, seed, own = st.hr["sweep_variant"], st.seeds[0], st.hr.get("bc") is None
    lams = [float(x) for x in st.hr["lambdas"]]
    out: list[Task] = []
    runs: dict[str, list[str]] = {hr.lam_key(0.0): [f"train-{v}-s{seed}"]} if 0.0 in lams else {}
    for lam in (x for x in lams if x > 0):
        for f in (range(st.folds) if own else (None,)):
            bc = f"{t}/bc-s{seed}-f{f}" if own else st.hr["bc"]["path"]
            out.append(Task(hr.train_id(v, lam, seed, f), "train",
                            {"variant": v, "seed": seed, "data": st.data, "train": dict(st.train),
                             "hr_lambda": lam, "hr_bc": bc}, (f"bc-s{seed}-f{f}",) if own else ()))
            runs.setdefault(hr.lam_key(lam), []).append(hr.train_id(v, lam, seed, f))
    scores = []
    for f in range(st.folds):
        models = {BC: {"run": f"{t}/bc-s{seed}-f{f}", "fit": None}}
        deps = [f"bc-s{seed}-f{f}"]
        for lam in lams:
            k = hr.lam_key(lam)
            if lam == 0:
                run, fid = f"train-{v}-s{seed}", f"fit-{v}-s{seed}-f{f}"
            else:
                run, fid = hr.train_id(v, lam, seed, f if own else None), hr.fit_id(v, lam, seed, f)
                out.append(Task(fid, "fit", {**fit, "variant": v, "model": f"{v} lambda {k}",
                                             "run": f"{t}/{run}", "fold": f, **fold_common}, (run,)))
            models[k] = {"run": f"{t}/{run}", "fit": f"{t}/{fid}/result.json"}
            deps.append(fid)
        out.append(Task(hr.cv_id(seed, f), "cv",
                        {"seed": seed, "data": st.data, "fold": f, **fold_common, "repeats": st.repeats,
                         "segment_s": st.segment_s, "models": models}, tuple(deps)))
        scores.append(hr.cv_id(seed, f))
    trainings = [r for rs in runs.values() for r in rs]
    out.append(Task(hr.SWEEP, hr.SWEEP,
                    {"variant": v, "seed": seed, "lambdas": lams, "scores": [f"{t}/{c}" for c in scores],
                     "runs": {k: [f"{t}/{r}" for r in rs] for k, rs in runs.items()}},
                    (*scores, *trainings)))
    return out


def _dependencies_first(tasks: list[Task]) -> list[Task]:
    """The tasks in their planned order, except that a task comes after all its dependencies
    (a ``_hr`` training after the sweep). A plan already in that order is returned as it is."""
    out: list[Task] = []
    placed: set[str] = set()
    rest = list(tasks)
    while rest:
        i = next((i for i, x in enumerate(rest) if all(d in placed for d in x.deps)), None)
        if i is None:
            raise ValueError(f"the study's tasks depend on each other in a cycle: {[x.id for x in rest]}")
        placed.add(rest[i].id)
        out.append(rest.pop(i))
    return out


def train_config(s: dict[str, Any], chosen: float | None = None) -> TrainConfig:
    """The training run a train task's settings ``s`` make: the preset, then the study's
    ``train`` overrides, then the task's variant, seed and data, and the human regulariser's
    weight and BC when it has them (``chosen``: the sweep's lambda*, for a weight that says
    :data:`fitting.study.hr_sweep.CHOSEN`). Here (not in
    ``fitting.study.tasks``) so the driver can check every run's settings before it
    writes anything or starts Ray, without importing the training stack."""
    over = dict(s["train"])
    d: dict[str, Any] = dict(PRESETS[over.pop("preset", "fast")])
    d.update(over)
    if "net_arch" in d:
        d["net_arch"] = tuple(d["net_arch"])
    # One process and one thread per task: the study already keeps every CPU busy with its
    # tasks (a learner process of its own would only compete; the run is the same either way).
    d.setdefault("learner_processes", 1)
    if "hr_lambda" in s:
        lam = s["hr_lambda"]
        if lam == hr.CHOSEN:
            if chosen is None:
                raise ValueError(f"the training's hr_lambda is {hr.CHOSEN!r}, and no lambda was given")
            lam = chosen
        d.update(hr_lambda=float(lam), hr_bc=str(s["hr_bc"]))
    return TrainConfig(**d, variant=s["variant"], seed=int(s["seed"]), data=s["data"], torch_threads=1)


def count_by_stage(tasks: list[Task]) -> dict[str, int]:
    """Tasks per stage; ``hr-sweep`` only when there is one (study.json's counts as before)."""
    n = {s: sum(1 for t in tasks if t.kind == s) for s in STAGES}
    return {s: c for s, c in n.items() if c or s in PLAIN_STAGES}
