"""The study's planned tasks run as a graph of Ray tasks: submitted, collected, stopped.

Why a module of its own: the command (``fitting.study.run``) decides what to run and
keeps study.json; how the tasks reach Ray is a job of its own: every task on one CPU,
linked by its dependencies' ObjectRefs so that Ray runs whatever is ready wherever a CPU
is free; the progress lines; a SIGTERM / Ctrl-C acted on between two ``ray.wait`` calls;
a task published on another node's disk named; joining ``--ray-address`` bounded in time.
Ray is imported inside the functions, so that planning a study never imports it.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from fitting.study import store as study_store
from fitting.study.checks import StudyError
from fitting.study.plan import STAGES, Task, count_by_stage

TASK_RETRIES = 2  # Ray re-runs a failed task this many times (its checkpoint makes that cheap)
WAIT_S = 1.0  # ray.wait's timeout: how soon a SIGTERM is acted on while tasks run
VISIBLE_S = 60.0  # how long a task's published folder may take to appear here (NFS caches)
INIT_TIMEOUT_S = 60.0  # joining --ray-address: ray.init's own retries take minutes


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


def init_ray(address: str | None, cpus: int | None) -> bool:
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
