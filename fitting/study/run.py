"""``python -m fitting.study``: the paper's whole study in one command, on Ray.

    python -m fitting.study --data PATH [--variants NC,MC,VC,VMC] [--seeds 0,1,2]
        [--folds 3] [--profile paper|quick|smoke] [--train-steps N] [--iters 500]
        [--train-batch-size N] [--train-gradient-steps N] [--train-tau X]
        [--train-time-preference P] [--train-stop-success X]
        [--train-context-k K] [--train-context-share X] [--train-context-obstacles X]
        [--initial 100] [--repeats 5] [--eval-data NAME=PATH ...]
        [--hr-lambdas 0,0.01,...] [--hr-sweep-variant VMC] [--hr-bc PATH]
        [--ray-address ADDR] [--cpus N] --out DIR

The tasks (``fitting.study.plan``) form a graph of Ray tasks (``fitting.study.graph``),
one CPU each, linked by their ObjectRefs, so Ray runs every task whose inputs exist on
whichever CPU is free, here or on a cluster (``--ray-address``). Without it a local Ray
runtime sized to the machine (or ``--cpus``) is started. Restart safety and outputs:
docs/study.md.
Exit code: 0 all tasks done, 1 some task failed (the others finished), 2 bad input (every
check runs before anything is written or Ray starts: ``fitting.study.checks``), 130 stopped
by SIGTERM or Ctrl-C (the command says how to continue).
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from data.readers.dut_read import resolve_root
from fitting.study import store as study_store
from fitting.study.checks import (  # noqa: F401 - re-exported: the command's API
    FORMAT,
    STUDY_JSON,
    StudyError,
    check_address,
    check_input,
    check_out,
    inputs,
    settings_from_args,
)
from fitting.study.graph import Stop, init_ray, run_graph
from fitting.study.plan import Task, count_by_stage, plan
from fitting.study.report import report_only, write_report
from pedmujoco.sim.config import INITIAL_BELIEFS
from pedmujoco.tools.atomic import atomic_write_json
from training.settings.time_preference import TIME_PREFERENCES

INTERRUPTED = 130  # exit code after SIGTERM / Ctrl-C, as training.sac.run's


def _dut_root() -> str | None:
    try:
        return str(resolve_root())
    except FileNotFoundError:
        return None


def _summary(state: dict[str, Any]) -> dict[str, Any]:
    recs = state["tasks"].values()
    statuses = [r["status"] for r in recs]
    s: dict[str, Any] = {k: statuses.count(k) for k in ("done", "reused", "failed", "skipped")}
    if "interrupted" in statuses:
        s["interrupted"] = statuses.count("interrupted")
    s["task_wall_s"] = sum(float(r.get("wall_s", 0.0)) for r in recs)
    s["task_cpu_s"] = sum(float(r.get("cpu_s", 0.0)) for r in recs)
    return s


def run_study(a: argparse.Namespace, argv: Sequence[str] = ()) -> int:
    st, old = check_input(a)  # every check: nothing is written or started before it returns
    out = Path(a.out)
    tasks_dir = (out / "tasks").resolve()
    tasks = plan(st, tasks_dir, _dut_root())
    if a.plan:
        study_store.repair(tasks_dir, [t.id for t in tasks], write=False)
        counts = count_by_stage(tasks)
        todo = sum(study_store.whole(tasks_dir, t.id) is None for t in tasks)
        print(f"{len(tasks)} tasks (" + ", ".join(f"{k} {v}" for k, v in counts.items())
              + f"), {todo} still to run; nothing was started")
        return 0
    if a.report_only:
        if old is None:
            raise StudyError(f"--report-only: {out / STUDY_JSON} does not exist (no study to report on)")
        return report_only(out, st, tasks, old)
    state: dict[str, Any] = {"format": FORMAT, "version": 1, "settings": st.to_dict(),
                             "inputs": inputs(st),
                             "invocations": int((old or {}).get("invocations", 0)) + 1,
                             "planned": count_by_stage(tasks), "tasks": {}}
    started = init_ray(a.ray_address, a.cpus)
    import ray  # off the import path (see graph._remote_execute)

    stop = Stop()
    stop.install()  # after ray.init, which installs its own SIGTERM handler
    try:
        return _run(a, argv, out, st, tasks, tasks_dir, state, old, started, stop)
    finally:
        stop.restore()
        if started and ray.is_initialized():
            ray.shutdown()


def _run(a: argparse.Namespace, argv: Sequence[str], out: Path, st: Any, tasks: list[Task],
         tasks_dir: Path, state: dict[str, Any], old: dict[str, Any] | None, started: bool,
         stop: Stop) -> int:
    import ray  # off the import path (see graph._remote_execute)

    study_store.repair(tasks_dir, [t.id for t in tasks], write=True)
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
    state["ray"] = {"address": a.ray_address or "local", "cpus": ray.cluster_resources().get("CPU")}
    w0 = time.perf_counter()

    def save() -> None:
        state["wall_s"] = time.perf_counter() - w0
        atomic_write_json(out / STUDY_JSON, state)

    out.mkdir(parents=True, exist_ok=True)
    interrupted = run_graph(tasks, tasks_dir, state, save, stop)
    if interrupted:
        if started:
            ray.shutdown()  # ends this runtime's workers (a cluster's end with the job)
        for tid, rec in state["tasks"].items():
            if rec["status"] in ("submitted", "pending"):
                fin = study_store.finished(tasks_dir, tid)  # it may have published meanwhile
                if fin is not None:
                    rec.update(status="done", wall_s=fin["wall_s"], cpu_s=fin["cpu_s"], host=fin.get("host"),
                               invocation=state["invocations"], attempts=fin.get("attempts", 1))
                else:
                    rec.update(status="interrupted")
    state["summary"] = _summary(state)
    save()  # first: the statuses survive even if the report is cut short
    write_report(out, st, tasks, state)
    save()
    s = state["summary"]
    if interrupted:
        name = signal.Signals(stop.signum or signal.SIGTERM).name
        print(f"{out}: interrupted by {name}: {s['done']} tasks run, {s['reused']} reused, "
              f"{s.get('interrupted', 0)} not finished (a training or fit continues from its "
              f"checkpoint); report {out / 'REPORT.md'}", file=sys.stderr)
        print(f"continue with: python -m fitting.study {shlex.join(argv)}", file=sys.stderr)
        return INTERRUPTED
    bad = {k: r["error"] for k, r in state["tasks"].items() if r["status"] in ("failed", "skipped")}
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
    ap.add_argument("--train-time-preference", default=None, choices=TIME_PREFERENCES,
                    help="the learners' objective in every training run (training.settings.time_preference; "
                         "default: the profile's; the studies published before issue 27: 'discounted')")
    ap.add_argument("--train-stop-success", type=float, default=None,
                    help="every training run stops once an evaluation reaches this success rate, "
                         "--train-steps being its cap (0 = never; default: the profile's)")
    ap.add_argument("--initial-belief", default=None, choices=INITIAL_BELIEFS,
                    help="the pedestrian's belief at an episode's start in training, hence in the "
                         "fits and evaluations of those runs (training.settings.config.TrainConfig."
                         "initial_belief; default: its default, 'fixation')")
    ap.add_argument("--train-context-k", type=int, default=None,
                    help="every training run's driver observes the K nearest context pedestrians ahead "
                         "(training.settings.config.TrainConfig.context_k; needs --data and every "
                         "--eval-data with context tracks, format v2; default 0: no context)")
    ap.add_argument("--train-context-share", type=float, default=None,
                    help="with --train-context-k: the share of training episodes started from a data "
                         "segment with its context (default: TrainConfig's, 0.5)")
    ap.add_argument("--train-context-obstacles", type=float, default=None,
                    help="with --train-context-k: the share of the empty-road episodes given a synthetic "
                         "pedestrian standing in the lane (TrainConfig.context_obstacles; default 0)")
    ap.add_argument("--hr-lambdas", default=None,
                    help="with _hr models in --variants: the human regulariser's weights swept on the "
                         "validation folds, 0 among them (default: the profile's, quick 0,0.01,0.03,0.1,0.3)")
    ap.add_argument("--hr-sweep-variant", default=None,
                    help="with _hr models: the plain variant the weight is swept on (default: VMC)")
    ap.add_argument("--hr-bc", default=None, metavar="PATH",
                    help="with _hr models: the BC folder they are kept near (another site's allowed; "
                         "default: each seed's own BC task, bc-sS)")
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
    args = list(sys.argv[1:] if argv is None else argv)
    a = build_parser().parse_args(args)
    try:
        return run_study(a, args)
    except (StudyError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
