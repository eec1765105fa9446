"""The study's tasks: the ONE place where ``fitting.study.run`` calls the project's APIs.

Each task is a plain function ``task(work, s) -> dict``: ``work`` is the task's own
(temporary) folder, ``s`` its JSON-able settings (paths as strings); it returns a small
JSON-able summary. Nothing here knows about Ray or about the study's folder layout
(``fitting.study.store`` runs a task in its folder and renames it when done), so the
functions can be ported onto a restructured code base by changing only this file.

Every task is deterministic given its settings (seeds included), and restartable:
a training run resumes from its checkpoint (``training.sac.launch.resume_run``), a fit from
its checkpoint (``fitting.optimise.bo.minimise(resume=True)``); BC, evaluation and scoring are
short and simply redone.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from data.canonical.load import load_set
from data.derived.splits import kfold_pairs
from fitting.evaluation.models import ModelSpec, load_policy, load_population
from fitting.evaluation.report import evaluate
from fitting.evaluation.rollout import full_segments, rollout
from fitting.optimise.bo_settings import BOSettings
from fitting.optimise.folds import fit_one
from fitting.optimise.setup import RunSpec, default_bounds, make_objective, policy_for_fit, subset
from fitting.study import figures as study_figures
from fitting.study import hr_sweep as hr
from fitting.study.plan import train_config  # light: the driver checks the runs' settings with it
from pedmujoco.task.scoring import scoring_population
from pedmujoco.task.variants import get_variant
from pedmujoco.tools.atomic import atomic_write_bytes, atomic_write_json
from training.bc.folder import save_bc
from training.bc.pipeline import BCConfig, fit_bc, losses_csv, plot_losses
from training.runfolder.checkpoint import NoWholeCheckpoint, has_checkpoint
from training.runfolder.run_dir import CHECKPOINT
from training.sac.launch import resume_run, start_run

TaskFn = Callable[[Path, dict[str, Any]], dict[str, Any]]


def _data(path: str, fold: int | None = None, folds: int = 0, fold_seed: int = 0,
          part: str = "train") -> Any:
    """The canonical set at ``path``, or the ``part`` ("train"/"test") of one of its folds."""
    data = load_set(path)
    if fold is None:
        return data
    f = kfold_pairs(data, folds, seed=fold_seed)[fold]
    return subset(data, f.train if part == "train" else f.test)


# --------------------------------------------------------------------------- train


def train_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """SAC training of one (variant, seed) on the data's start states and site.

    Resumes from ``work/checkpoint`` when an earlier attempt left one; otherwise starts
    afresh (a folder without a checkpoint holds nothing worth keeping, nor does one whose
    checkpoints lack a file: a study folder copied back after a shutdown once came without
    the replay buffers, and every retry failed on them). A ``_hr`` model's weight is the
    sweep's pick, read from its sweep.json now (its settings say so)."""
    chosen = None
    if s.get("hr_lambda") == hr.CHOSEN:
        doc = json.loads((Path(s["hr_sweep"]) / hr.SWEEP_JSON).read_text(encoding="utf-8"))
        chosen = float(doc["chosen"])
    cfg = train_config(s, chosen)
    has_ckpt = has_checkpoint(work)
    if has_ckpt:
        try:
            tr = resume_run(work)
        except NoWholeCheckpoint as e:
            print(f"note: {e}; the study starts this run again from step 0", file=sys.stderr)
            has_ckpt = False
    if not has_ckpt:
        for p in list(work.iterdir()):
            shutil.rmtree(p) if p.is_dir() else p.unlink()
        tr = start_run(cfg, work)
    reason = tr.run()
    out = {"stop": reason, "env_steps": int(tr.env_steps), "grad_steps": int(tr.grad_steps()),
           "resumed": has_ckpt}
    return out if chosen is None else {**out, "hr_lambda": chosen}


def train_cleanup(final: Path) -> None:
    """After a run is finished its checkpoint (replay buffers: the bulk) is not needed."""
    for c in (CHECKPOINT, f"{CHECKPOINT}.old"):
        shutil.rmtree(final / c, ignore_errors=True)


# --------------------------------------------------------------------------- BC


def bc_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """Behavioural cloning on all pairs, or (``fold`` given) on that fold's training pairs
    only: the validation pairs are not in the set the nets are fitted on."""
    data = _data(s["data"], s.get("fold"), s.get("folds", 0), s.get("fold_seed", 0), "train")
    cfg = BCConfig(data=s["data"], out=str(work), ped_epochs=int(s["ped_epochs"]),
                   veh_epochs=int(s["veh_epochs"]), seed=int(s["seed"]))
    policy, results, split = fit_bc(data, cfg, where=s["data"])
    save_bc(work, results["pedestrian"], results["vehicle"], policy.dt,
            extra={"settings": dict(s), "split": split})
    atomic_write_bytes(work / "losses.csv", losses_csv(results))
    plot_losses(results, work / "loss_curves.png")
    return {"train_pairs": split["train"]}


# --------------------------------------------------------------------------- fit


def fit_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """Bayesian optimisation of one trained run's population on all pairs or on one
    fold's training pairs (``fitting.optimise.folds.fit_one``; resumes from its checkpoint)."""
    data = _data(s["data"], s.get("fold"), s.get("folds", 0), s.get("fold_seed", 0), "train")
    policy = policy_for_fit(RunSpec(s["variant"], s["run"]), data)
    obj = make_objective(policy, data, int(s["repeats"]), int(s["seed"]), float(s["segment_s"]))
    settings = BOSettings(n_calls=int(s["iters"]), n_initial=int(s["initial"]), seed=int(s["seed"]))
    context: dict[str, Any] = {k: s[k] for k in ("variant", "seed", "fold", "folds", "fold_seed", "repeats",
                                  "segment_s", "data_sha256") if k in s}
    res = fit_one(obj, s["variant"], default_bounds(s["variant"]), settings, work, resume=True,
                  context=context, progress=False, label=s.get("model", s["variant"]))
    return {"best": dict(res.best), "nll": float(res.nll), "evaluations": len(res.evaluations)}


# --------------------------------------------------------------------------- evaluate / score


def _policies(models: dict[str, dict[str, Any]], data: Any) -> dict[str, tuple[Any, Any, str]]:
    """name -> (JointPolicy, Population, where the population comes from)."""
    out = {}
    for name, m in models.items():
        pol = load_policy(name, m["run"], data)
        assert pol is not None  # a study's model is a run or a BC folder, never the replay
        fit = load_population(m["fit"]) if m.get("fit") else None
        source = Path(m["fit"]).parent.name if m.get("fit") else None
        out[name] = (pol, *scoring_population(get_variant(pol.variant), fit, source))
    return out


def evaluate_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """``fitting.evaluate.evaluate`` of BC and every fitted variant on one data set (full
    length), its tables and (``figures``, the main data set) its figures plus the study's
    site and gaze figures."""
    data = _data(s["data"])
    specs = [ModelSpec("replay", "replay", None, None, "n/a (replay of the real data)")]
    pols = _policies(s["models"], data)
    for name, (pol, pop, src) in pols.items():
        specs.append(ModelSpec(name, s["models"][name]["run"], pol, pop, src))
    figures = bool(s.get("figures", True))
    doc = evaluate(data, specs, work, int(s["repeats"]), int(s["seed"]), make_figures=figures,
                   data_path=s["data"])
    if not figures:
        return {"models": list(doc["models"]), "figures": []}
    segs = full_segments(data)
    row = study_figures.representative_row(doc, segs)
    rolls = {n: rollout(p, p.variant, pop, [segs[row]], 1, int(s["seed"]), data=data)
             for n, (p, pop, _) in pols.items()}
    figs = study_figures.site_and_gaze(data.pairs[row], rolls, work, s.get("dut_root"))
    return {"models": list(doc["models"]), "figures": figs}


def cv_score_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """Validation composite NLL (2 s segments, ``fitting.evaluation.objective.Objective``) of every
    model fitted on the other folds, on this fold's pairs."""
    val = _data(s["data"], s["fold"], s["folds"], s["fold_seed"], "test")
    scores, collisions = {}, {}
    for name, (pol, pop, _) in _policies(s["models"], val).items():
        obj = make_objective(pol, val, int(s["repeats"]), int(s["seed"]), float(s["segment_s"]))
        r = obj.details(pop)  # the value obj(pop) gives, and the rollouts behind it
        scores[name] = float(r.nll)
        collisions[name] = float(r.rollouts.collided.mean()) if r.rollouts.n else float("nan")
    doc = {"fold": s["fold"], "validation_nll": scores, "test_pairs": [p.pair_id for p in val.pairs],
           "collision_rate": collisions}
    atomic_write_json(work / "scores.json", doc)
    return doc


def _final_success(run: str) -> float | None:
    """The success rate of a training run's last evaluation (eval.csv), None without one."""
    try:
        with open(Path(run) / "eval.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    return float(rows[-1]["success_rate"]) if rows else None


def hr_sweep_task(work: Path, s: dict[str, Any]) -> dict[str, Any]:
    """The regulariser's weight: the curve of the sweep's validation scores (one per fold) and
    trainings, and lambda* (``fitting.study.hr_sweep.sweep_curve``), into sweep.json."""
    scores = [json.loads((Path(p) / "scores.json").read_text(encoding="utf-8")) for p in s["scores"]]
    success = {k: [_final_success(r) for r in runs] for k, runs in s["runs"].items()}
    doc = hr.sweep_curve(s["variant"], int(s["seed"]), s["lambdas"], scores, success)
    atomic_write_json(work / hr.SWEEP_JSON, doc)
    return {"chosen": doc["chosen"], "bc_like_from": doc["bc_like_from"]}


TASKS: dict[str, TaskFn] = {"train": train_task, "bc": bc_task, "fit": fit_task,
                            "evaluate": evaluate_task, "cv": cv_score_task, hr.SWEEP: hr_sweep_task}
CLEANUP: dict[str, Callable[[Path], None]] = {"train": train_cleanup}
