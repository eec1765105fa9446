"""``python -m fitting.study``: the paper's whole study in one command, on Ray.

    python -m fitting.study --data PATH [--variants NC,MC,VC,VMC] [--seeds 0,1,2]
        [--folds 3] [--profile paper|quick|smoke] [--train-steps N] [--iters 500]
        [--train-batch-size N] [--train-gradient-steps N] [--train-tau X]
        [--initial 100] [--repeats 5] [--eval-data NAME=PATH ...]
        [--ray-address ADDR] [--cpus N] --out DIR

The tasks (``fitting.study_plan``) form a graph of Ray tasks, one CPU each, linked by
their ObjectRefs, so Ray runs every task whose inputs exist on whichever CPU is free,
here or on a cluster (``--ray-address``). Without it a local Ray runtime sized to the
machine (or ``--cpus``) is started. Restart safety and outputs: docs/study.md.
Exit code: 0 all tasks done, 1 some task failed (the others finished), 2 bad input.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from data.canonical import load_set
from data.dut import resolve_root
from fitting import study_store
from fitting.study_plan import STAGES, Task, count_by_stage, plan
from fitting.study_profiles import StudySettings, profile_defaults, setting_differences
from fitting.study_report import write_report
from pedmujoco.atomic import atomic_write_json
from pedmujoco.sim_config import INITIAL_BELIEFS
from pedmujoco.variants import VARIANTS
from training.config import TrainConfig

FORMAT = "pedmujoco-study"
STUDY_JSON = "study.json"
TASK_RETRIES = 2  # Ray re-runs a failed task this many times (its checkpoint makes that cheap)


class StudyError(ValueError):
    """Bad input; the message names the argument, file or setting."""


# --------------------------------------------------------------------------- input


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _csv_path(text: str, what: str) -> Path:
    p = Path(text)
    if not p.is_file():
        raise StudyError(f"{what} {text}: no such file")
    meta = p.with_suffix(".meta.json")
    if not meta.is_file():
        raise StudyError(f"{what} {text}: its metadata file {meta} is missing")
    try:
        load_set(p)
    except ValueError as e:
        raise StudyError(f"{what} {text}: not a valid canonical data set: {e}") from e
    return p.resolve()


def _int_list(text: str, what: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise StudyError(f"{what} {text!r}: expected comma-separated integers") from None
    if not vals or len(set(vals)) != len(vals):
        raise StudyError(f"{what} {text!r}: expected distinct integers")
    return vals


def settings_from_args(a: argparse.Namespace) -> StudySettings:
    """Profile, then the explicit options; every value checked, nothing written."""
    d = profile_defaults(a.profile)
    variants = tuple(v.strip() for v in a.variants.split(",") if v.strip())
    bad = [v for v in variants if v not in VARIANTS]
    if not variants or bad or len(set(variants)) != len(variants):
        raise StudyError(f"--variants {a.variants!r}: unknown or repeated name(s) {bad or variants}; "
                         f"known: {', '.join(VARIANTS)}")
    data = _csv_path(a.data, "--data")
    if a.seeds is not None:
        d["seeds"] = _int_list(a.seeds, "--seeds")
    for k in ("folds", "iters", "initial", "repeats"):
        if getattr(a, k) is not None:
            d[k] = getattr(a, k)
    for opt, key in (("train_steps", "steps"), ("train_batch_size", "batch_size"),
                     ("train_gradient_steps", "gradient_steps")):
        v = getattr(a, opt)
        if v is not None:
            if v < 1:
                raise StudyError(f"--{opt.replace('_', '-')} must be >= 1, got {v}")
            d["train"][key] = v
    if a.train_tau is not None:
        try:
            TrainConfig(tau=a.train_tau)  # its own range check, not a copy of it
        except ValueError as e:
            raise StudyError(f"--train-tau: {e}") from e
        d["train"]["tau"] = a.train_tau
    if a.initial_belief is not None:  # only when given: a study without it keeps its settings
        d["train"]["initial_belief"] = a.initial_belief
    if d["repeats"] < 1:
        raise StudyError(f"--repeats must be >= 1, got {d['repeats']}")
    if not 1 <= d["initial"] <= d["iters"]:
        raise StudyError(f"--initial must be in [1, --iters={d['iters']}], got {d['initial']}")
    n_pairs = len(load_set(data).pairs)
    if not 2 <= d["folds"] <= n_pairs:
        raise StudyError(f"--folds must be in [2, {n_pairs}] (pairs in {a.data}), got {d['folds']}")
    evals = []
    for item in a.eval_data:
        name, sep, path = item.partition("=")
        if not sep or not name.isidentifier() or name == "data":
            raise StudyError(f"--eval-data {item!r}: expected NAME=PATH with NAME a word other than 'data'")
        p = _csv_path(path, f"--eval-data {name}:")
        evals.append((name, str(p), _sha256(p)))
    if len({e[0] for e in evals}) != len(evals):
        raise StudyError("--eval-data: repeated NAME")
    return StudySettings(data=str(data), data_sha256=_sha256(data), profile=a.profile, variants=variants,
                         seeds=tuple(d["seeds"]), folds=d["folds"], iters=d["iters"], initial=d["initial"],
                         repeats=d["repeats"], eval_repeats=d["eval_repeats"],
                         bc_ped_epochs=d["bc_ped_epochs"], bc_veh_epochs=d["bc_veh_epochs"],
                         train=d["train"], eval_data=tuple(evals))


def check_out(out: Path, st: StudySettings) -> dict[str, Any] | None:
    """``--out`` is new, empty, or this study (same settings); returns its study.json."""
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out} exists and is not a folder; nothing was written")
    if not out.is_dir() or not any(out.iterdir()):
        return None
    sj = out / STUDY_JSON
    try:
        doc = json.loads(sj.read_text(encoding="utf-8")) if sj.is_file() else None
    except (OSError, json.JSONDecodeError):
        doc = None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise StudyError(f"--out {out} is not empty and holds no study ({STUDY_JSON} missing or "
                         "of another format); nothing was written. Choose a new or empty folder")
    diff = setting_differences(doc.get("settings", {}), st.to_dict())
    if diff:
        old, new = doc["settings"], st.to_dict()
        parts = [f"{k}: {old.get(k)!r} in {sj}, {new.get(k)!r} now" for k in diff]
        raise StudyError(f"--out {out} holds this study with other settings ({'; '.join(parts)}); "
                         "re-run with the same settings or choose a new --out")
    return doc


def check_address(address: str) -> None:
    """Fail fast (seconds, not Ray's minute-long retries) when nothing listens there."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise StudyError(f"--ray-address {address!r}: expected HOST:PORT of a Ray head node")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise StudyError(f"--ray-address {address}: cannot reach a Ray head node there ({e}); "
                         "start one with `ray start --head` or leave the option out") from e


# --------------------------------------------------------------------------- execution


class Progress:
    """One line per stage: tasks done / total, failures, ETA from the stage's pace."""

    def __init__(self, tasks: list[Task], stream: Any = sys.stderr) -> None:
        self.total = count_by_stage(tasks)
        self.done = {s: 0 for s in STAGES}
        self.failed = {s: 0 for s in STAGES}
        self.t0 = time.perf_counter()
        self.stream = stream

    def update(self, stage: str, ok: bool) -> None:
        self.done[stage] += 1
        self.failed[stage] += 0 if ok else 1
        n, tot = self.done[stage], self.total[stage]
        el = time.perf_counter() - self.t0
        eta = f"ETA {el / n * (tot - n):.0f} s" if n < tot else f"finished at {el:.0f} s"
        fail = f", {self.failed[stage]} failed" if self.failed[stage] else ""
        print(f"[{stage}] {n}/{tot} done{fail}, {eta}", file=self.stream, flush=True)


def _remote_execute() -> Any:
    import ray  # heavy and only needed to run the graph: off the import path of planning

    @ray.remote(num_cpus=1)
    def run_task(tasks: str, task_id: str, kind: str, settings: dict[str, Any], *deps: Any) -> dict:
        return study_store.execute(tasks, task_id, kind, settings)

    return run_task


def run_graph(tasks: list[Task], tasks_dir: Path, state: dict[str, Any], save: Any) -> None:
    """Submit every unfinished task with its dependencies' ObjectRefs, collect as they end."""
    import ray  # off the import path (see _remote_execute)

    run_task = _remote_execute().options(max_retries=TASK_RETRIES, retry_exceptions=True)
    refs: dict[str, Any] = {}
    pending: dict[Any, str] = {}
    prog = Progress(tasks)
    for t in tasks:
        rec = state["tasks"][t.id]
        if rec["status"] == "reused":
            prog.update(t.kind, True)
            continue
        deps = [refs[d] for d in t.deps if d in refs]
        refs[t.id] = run_task.remote(str(tasks_dir), t.id, t.kind, t.settings, *deps)
        pending[refs[t.id]] = t.id
        rec["status"] = "submitted"
    save()
    by_id = {t.id: t for t in tasks}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            tid = pending.pop(ref)
            rec = state["tasks"][tid]
            try:
                doc = ray.get(ref)
                rec.update(status="done", wall_s=doc["wall_s"], cpu_s=doc["cpu_s"], host=doc["host"],
                           invocation=state["invocations"], attempts=doc.get("attempts", 1))
            except Exception as e:  # a RayTaskError (after Ray's retries) or a lost worker
                bad = [d for d in by_id[tid].deps if state["tasks"][d]["status"] in ("failed", "skipped")]
                if bad:
                    rec.update(status="skipped", error=f"dependency {bad[0]} did not finish")
                else:
                    cause = getattr(e, "cause", None) or e
                    rec.update(status="failed", error=f"{type(cause).__name__}: {cause}"[:2000],
                               attempts=study_store.attempts_so_far(tasks_dir, tid))
            prog.update(by_id[tid].kind, rec["status"] == "done")
            save()
    # Ray may report a dependant's error before its dependency's: classify again in graph order.
    for t in tasks:
        rec = state["tasks"][t.id]
        bad = [d for d in t.deps if state["tasks"][d]["status"] in ("failed", "skipped")]
        if rec["status"] == "failed" and bad:
            rec.update(status="skipped", error=f"dependency {bad[0]} did not finish")
    save()


def _init_ray(address: str | None, cpus: int | None) -> bool:
    """Connect (True if this call started or joined a runtime it must shut down)."""
    import ray  # off the import path (see _remote_execute)

    if ray.is_initialized():  # a caller (a test) already holds a runtime: use it
        return False
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(address="local", num_cpus=cpus or os.cpu_count() or 1, include_dashboard=False,
                 log_to_driver=False)
    return True


def _dut_root() -> str | None:
    try:
        return str(resolve_root())
    except FileNotFoundError:
        return None


def run_study(a: argparse.Namespace) -> int:
    st = settings_from_args(a)
    out = Path(a.out)
    old = check_out(out, st)
    if a.ray_address:
        check_address(a.ray_address)
    if a.cpus is not None and a.cpus < 1:
        raise StudyError(f"--cpus must be >= 1, got {a.cpus}")
    tasks_dir = (out / "tasks").resolve()
    tasks = plan(st, tasks_dir, _dut_root())
    if a.plan:
        counts = count_by_stage(tasks)
        todo = sum(study_store.finished(tasks_dir, t.id) is None for t in tasks)
        print(f"{len(tasks)} tasks (" + ", ".join(f"{k} {v}" for k, v in counts.items())
              + f"), {todo} still to run; nothing was started")
        return 0
    if a.report_only:
        if old is None:
            raise StudyError(f"--report-only: {out / STUDY_JSON} does not exist (no study to report on)")
        write_report(out, st, tasks, old)  # study.json (statuses, timings) stays as it is
        print(f"{out}: report rewritten from the finished tasks: {out / 'REPORT.md'}")
        return 0
    state: dict[str, Any] = {"format": FORMAT, "version": 1, "settings": st.to_dict(),
                             "invocations": int((old or {}).get("invocations", 0)) + 1,
                             "planned": count_by_stage(tasks), "tasks": {}}
    prev = (old or {}).get("tasks", {})
    for t in tasks:
        fin = study_store.finished(tasks_dir, t.id)
        rec: dict[str, Any] = {"kind": t.kind, "deps": list(t.deps), "settings": t.settings,
                               "status": "pending"}
        if fin is not None:
            p = prev.get(t.id, {})
            rec.update(status="reused", wall_s=fin["wall_s"], cpu_s=fin["cpu_s"], host=fin.get("host"),
                       invocation=p.get("invocation"))
        state["tasks"][t.id] = rec
    started = _init_ray(a.ray_address, a.cpus)
    import ray  # off the import path (see _remote_execute)

    state["ray"] = {"address": a.ray_address or "local", "cpus": ray.cluster_resources().get("CPU")}
    w0 = time.perf_counter()

    def save() -> None:
        state["wall_s"] = time.perf_counter() - w0
        atomic_write_json(out / STUDY_JSON, state)

    out.mkdir(parents=True, exist_ok=True)
    try:
        run_graph(tasks, tasks_dir, state, save)
    finally:
        if started:
            ray.shutdown()
    statuses = [r["status"] for r in state["tasks"].values()]
    state["summary"] = {s: statuses.count(s) for s in ("done", "reused", "failed", "skipped")}
    state["summary"]["task_wall_s"] = sum(float(r.get("wall_s", 0.0)) for r in state["tasks"].values())
    state["summary"]["task_cpu_s"] = sum(float(r.get("cpu_s", 0.0)) for r in state["tasks"].values())
    write_report(out, st, tasks, state)
    save()
    bad = {k: r["error"] for k, r in state["tasks"].items() if r["status"] in ("failed", "skipped")}
    s = state["summary"]
    print(f"{out}: {s['done']} tasks run, {s['reused']} reused, {s['failed']} failed, "
          f"{s['skipped']} skipped; wall {state['wall_s']:.0f} s; report {out / 'REPORT.md'}")
    for k, e in bad.items():
        print(f"  {k}: {e}", file=sys.stderr)
    return 1 if bad else 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m fitting.study", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--data", required=True, help="canonical CSV (its .meta.json beside it)")
    ap.add_argument("--out", required=True, help="study folder (new, empty, or this study to continue)")
    ap.add_argument("--variants", default="NC,MC,VC,VMC", help="comma-separated model variants")
    ap.add_argument("--profile", default="paper", choices=("paper", "quick", "smoke"),
                    help="the study's size (docs/study.md); the default is the paper's")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds (default: the profile's)")
    ap.add_argument("--folds", type=int, default=None, help="K of the K-fold check (default: profile)")
    ap.add_argument("--train-steps", type=int, default=None, help="joint env steps per training run")
    ap.add_argument("--train-batch-size", type=int, default=None,
                    help="SAC minibatch of every training run (default: the profile's)")
    ap.add_argument("--train-gradient-steps", type=int, default=None,
                    help="SAC gradient steps per training call (default: the profile's; the DUT study "
                         "published before 2026-12-18's schedule change: --train-batch-size 256 "
                         "--train-gradient-steps 4 --train-tau 0.005)")
    ap.add_argument("--train-tau", type=float, default=None,
                    help="Polyak coefficient of the target critics in every training run "
                         "(default: the profile's)")
    ap.add_argument("--initial-belief", default=None, choices=INITIAL_BELIEFS,
                    help="the pedestrian's belief at an episode's start in training, hence in the "
                         "fits and evaluations of those runs (training.config.TrainConfig."
                         "initial_belief; default: its default, 'fixation')")
    ap.add_argument("--iters", type=int, default=None, help="BO evaluations per fit")
    ap.add_argument("--initial", type=int, default=None, help="initial random BO points per fit")
    ap.add_argument("--repeats", type=int, default=None, help="rollouts per 2 s segment in the fits")
    ap.add_argument("--eval-data", action="append", default=[], metavar="NAME=PATH",
                    help="another canonical data set to evaluate the fitted models on")
    ap.add_argument("--ray-address", default=None, help="HOST:PORT of a running Ray head node")
    ap.add_argument("--cpus", type=int, default=None, help="CPUs of the local Ray runtime (default: all)")
    ap.add_argument("--plan", action="store_true", help="print the task counts and exit (writes nothing)")
    ap.add_argument("--report-only", action="store_true",
                    help="rewrite REPORT.md, results.json and figures/ from the finished tasks of this "
                         "study (same settings), starting no task and leaving study.json as it is")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        return run_study(a)
    except (StudyError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
