"""``python -m fitting.study``: the paper's whole study in one command, on Ray.

    python -m fitting.study --data PATH [--variants NC,MC,VC,VMC] [--seeds 0,1,2]
        [--folds 3] [--profile paper|quick|smoke] [--train-steps N] [--iters 500]
        [--train-batch-size N] [--train-gradient-steps N] [--train-tau X]
        [--train-time-preference P] [--train-stop-success X]
        [--initial 100] [--repeats 5] [--eval-data NAME=PATH ...]
        [--ray-address ADDR] [--cpus N] --out DIR

The tasks (``fitting.study.plan``) form a graph of Ray tasks, one CPU each, linked by
their ObjectRefs, so Ray runs every task whose inputs exist on whichever CPU is free,
here or on a cluster (``--ray-address``). Without it a local Ray runtime sized to the
machine (or ``--cpus``) is started. Restart safety and outputs: docs/study.md.
Exit code: 0 all tasks done, 1 some task failed (the others finished), 2 bad input (every
check runs before anything is written or Ray starts: ``fitting.study.checks``), 130 stopped
by SIGTERM or Ctrl-C (the command says how to continue).
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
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
from fitting.study.plan import STAGES, Task, count_by_stage, plan
from fitting.study.report import report_only, write_report
from pedmujoco.sim.config import INITIAL_BELIEFS
from pedmujoco.tools.atomic import atomic_write_json
from training.settings.time_preference import TIME_PREFERENCES

TASK_RETRIES = 2  # Ray re-runs a failed task this many times (its checkpoint makes that cheap)
WAIT_S = 1.0  # ray.wait's timeout: how soon a SIGTERM is acted on while tasks run
VISIBLE_S = 60.0  # how long a task's published folder may take to appear here (NFS caches)
INIT_TIMEOUT_S = 60.0  # joining --ray-address: ray.init's own retries take minutes
INTERRUPTED = 130  # exit code after SIGTERM / Ctrl-C, as training.sac.run's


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


class Stop:
    """SIGTERM / Ctrl-C of the driver, noted here and acted on between two ``ray.wait``
    calls: the driver then cancels what runs, records it as interrupted (not
    "submitted", not "failed"), writes study.json and the report, and says how to
    continue. Replaces Ray's own handler (``sys.exit`` inside ``ray.wait``: a stack dump
    and every task left "submitted")."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __call__(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # Python installs handlers in the main thread only (a caller's thread: theirs)
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._old[sig] = signal.signal(sig, self)

    def restore(self) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)


def _published_here(tasks_dir: Path, tid: str, doc: dict[str, Any]) -> None:
    """A task that finished on another node published its folder there: unless ``--out`` is
    on storage every node shares, at the same path, the driver (the report, the dependants
    on other nodes) never sees it. FileNotFoundError, after ``VISIBLE_S``, saying so."""
    deadline = time.monotonic() + VISIBLE_S
    while study_store.finished(tasks_dir, tid) is None:
        if time.monotonic() > deadline:
            raise FileNotFoundError(
                f"{tid} finished on host {doc.get('host')} (pid {doc.get('pid')}), but its folder "
                f"{tasks_dir / tid} is not there for this driver: --out must be on storage that "
                "every Ray node shares, at the same path (docs/study.md, 'Running on a real cluster')")
        time.sleep(0.5)


def _dependency_failed(t: Task, state: dict[str, Any]) -> str | None:
    return next((d for d in t.deps if state["tasks"][d]["status"] in ("failed", "skipped")), None)


def run_graph(tasks: list[Task], tasks_dir: Path, state: dict[str, Any], save: Any,
              stop: Stop | None = None) -> bool:
    """Submit every unfinished task with its dependencies' ObjectRefs, collect as they end.
    Returns True when ``stop`` ended it early (what still ran was cancelled)."""
    import ray  # off the import path (see _remote_execute)

    stop = stop or Stop()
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
    while pending and stop.signum is None:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
        for ref in ready:
            tid = pending.pop(ref)
            rec = state["tasks"][tid]
            try:
                doc = ray.get(ref)
                _published_here(tasks_dir, tid, doc)
                rec.update(status="done", wall_s=doc["wall_s"], cpu_s=doc["cpu_s"], host=doc["host"],
                           invocation=state["invocations"], attempts=doc.get("attempts", 1))
            except Exception as e:  # a RayTaskError (after Ray's retries) or a lost worker
                bad = _dependency_failed(by_id[tid], state)
                if bad:
                    rec.update(status="skipped", error=f"dependency {bad} did not finish")
                else:
                    cause = getattr(e, "cause", None) or e
                    rec.update(status="failed", error=f"{type(cause).__name__}: {cause}"[:2000],
                               attempts=study_store.attempts_so_far(tasks_dir, tid))
            prog.update(by_id[tid].kind, rec["status"] == "done")
            save()
    if pending:  # stopped: end what runs (a training or fit resumes from its checkpoint)
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone: nothing to end
                pass
        return True
    # Ray may report a dependant's error before its dependency's: classify again in graph order.
    for t in tasks:
        rec = state["tasks"][t.id]
        bad = _dependency_failed(t, state)
        if rec["status"] == "failed" and bad:
            rec.update(status="skipped", error=f"dependency {bad} did not finish")
    save()
    return False


def _init_ray(address: str | None, cpus: int | None) -> bool:
    """Connect (True if this call started or joined a runtime it must shut down).

    Joining ``address`` is bounded by ``INIT_TIMEOUT_S``: past it the driver says so,
    naming the address, and exits 2 (nothing is written before Ray is up)."""
    import ray  # off the import path (see _remote_execute)

    if ray.is_initialized():  # a caller (a test) already holds a runtime: use it
        return False
    if not address:
        ray.init(address="local", num_cpus=cpus or os.cpu_count() or 1, include_dashboard=False,
                 log_to_driver=False)
        return True

    def give_up() -> None:
        print(f"error: --ray-address {address}: no Ray head node answered within {INIT_TIMEOUT_S:.0f} s "
              "(ray.init); check the address and that `ray start --head` runs there; nothing was "
              "written", file=sys.stderr, flush=True)
        os._exit(2)

    timer = threading.Timer(INIT_TIMEOUT_S, give_up)
    timer.daemon = True
    timer.start()
    try:
        ray.init(address=address, log_to_driver=False)
    except Exception as e:  # ConnectionError, an authentication error, a version mismatch
        raise StudyError(f"--ray-address {address}: cannot join the Ray cluster there "
                         f"({type(e).__name__}: {e}); nothing was written") from None
    finally:
        timer.cancel()
    return True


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
    started = _init_ray(a.ray_address, a.cpus)
    import ray  # off the import path (see _remote_execute)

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
    import ray  # off the import path (see _remote_execute)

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
