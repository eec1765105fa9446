"""The study's task graph, from its settings (no Ray, no I/O: a pure function).

Per seed: train(variant, seed) on the data's start states; BC on all pairs and per
fold on the training folds; fit(variant, seed) on all pairs and fit(variant, seed,
fold) on each fold's training pairs; evaluate(data set, seed) of BC and every fitted
variant on ``--data`` and each ``--eval-data`` set; cv(seed, fold): validation NLL of
every variant and BC on the fold. A task's ``deps`` are the ids whose outputs it reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from fitting.study.profiles import StudySettings
from training.settings.config import PRESETS, TrainConfig

STAGES = ("train", "bc", "fit", "evaluate", "cv")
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
            out.append(Task(f"train-{v}-s{seed}", "train",
                            {"variant": v, "seed": seed, "data": st.data, "train": dict(st.train)}, ()))
        bc = {"seed": seed, "data": st.data, "ped_epochs": st.bc_ped_epochs,
              "veh_epochs": st.bc_veh_epochs}
        out.append(Task(f"bc-s{seed}", "bc", {**bc, "fold": None}, ()))
        for f in range(st.folds):
            out.append(Task(f"bc-s{seed}-f{f}", "bc", {**bc, "fold": f, **fold_common}, ()))
        fit = {"seed": seed, "data": st.data, "data_sha256": st.data_sha256, "iters": st.iters,
               "initial": st.initial, "repeats": st.repeats, "segment_s": st.segment_s}
        for v in st.variants:
            run = f"{t}/train-{v}-s{seed}"
            out.append(Task(f"fit-{v}-s{seed}", "fit", {**fit, "variant": v, "run": run, "fold": None},
                            (f"train-{v}-s{seed}",)))
            for f in range(st.folds):
                out.append(Task(f"fit-{v}-s{seed}-f{f}", "fit",
                                {**fit, "variant": v, "run": run, "fold": f, **fold_common},
                                (f"train-{v}-s{seed}",)))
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
    return out


def train_config(s: dict[str, Any]) -> TrainConfig:
    """The training run a train task's settings ``s`` make: the preset, then the study's
    ``train`` overrides, then the task's variant, seed and data. Here (not in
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
    return TrainConfig(**d, variant=s["variant"], seed=int(s["seed"]), data=s["data"], torch_threads=1)


def count_by_stage(tasks: list[Task]) -> dict[str, int]:
    return {s: sum(1 for t in tasks if t.kind == s) for s in STAGES}
