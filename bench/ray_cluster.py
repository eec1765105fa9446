"""The study on a two-node Ray cluster whose worker node is lost mid-study.

    python bench/ray_cluster.py [--data PATH] [--eval-data NAME=PATH] [--variants NC,VMC]
        [--profile smoke] [--kill-after 3] [--worker-done 0] [--any-task] [--local-disk]
        [--out DIR [--keep] [--reuse-reference]]

1. An uninterrupted reference: ``python -m fitting.study`` on a local runtime (``--cpus 2``).
2. A cluster on 127.0.0.1: a head node and a worker node, each a separate
   ``ray start --block`` child of this script in its own process group (its own session),
   1 CPU each, every port chosen free here and each node's own ``--temp-dir``, so other Ray
   instances on the machine are neither seen nor touched.
3. The same study through ``--ray-address``. Once ``--kill-after`` tasks are finished (of them
   ``--worker-done`` on the worker node) and the worker node is running a training task past
   its first checkpoint, every process of the
   worker node (``ray start``'s process group: its raylet and agents; and its Ray workers,
   each in a group of its own in the node's session) is SIGKILLed at once: the machine is
   lost. Ray retries what ran there on the head; if the study still fails, the same command
   is run again (it resumes).
4. ``results.json`` of the cluster run must be byte-identical to the reference's.
5. ``--local-disk``: the study once more on a fresh cluster whose worker node sees its own
   empty folder at ``--out`` (a tmpfs in a mount namespace of its own: ``unshare -m``, root
   only), as a machine would whose ``--out`` is on its local disk. The study must end with
   exit 1, the task that ran there ``failed`` with an error naming ``--out``, the report
   written (not a task marked done whose output nobody else can read).

Prints what it measured (wall times, when the node was lost, which tasks ran on which node,
the attempts of the lost tasks, how long Ray took to run them elsewhere) and exits 1 if the
results differ or the study did not finish. Only processes this script started are ended:
a node's process group by the PID of its ``ray start``, then what is left of that node's
session by PID (never by name, never ``ray stop``: other Ray instances keep running).
Without ``--data`` it writes the synthetic data of tests/test_study.py (6 + 4 pairs of 4 s).
The worker node must get a training task: give at least two variants (the head has 1 CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RAY = str(Path(sys.executable).parent / "ray")
DT = 0.1  # s


# --------------------------------------------------------------------------- data


def write_synthetic(path: Path, n_pairs: int, seed: int) -> Path:
    """tests/test_study.py's data: pedestrians crossing at 1-1.6 m/s, vehicles braking or cruising."""
    from data.canonical.load import Pair, make_set, write_set
    from pedmujoco.world.geometry import SiteGeometry

    g = np.random.default_rng(seed)
    n = int(round(4.0 / DT)) + 1
    meta = {"clip": "c", "ped_track_id": 1, "veh_track_id": 2, "time_offset_s": 0.0, "n_others_within_10m": 0}
    pairs = []
    for i in range(n_pairs):
        t = np.arange(n) * DT
        v0, a = g.uniform(6, 11), g.choice([0.0, -1.5])
        v = np.maximum(v0 + a * t, 0.0)
        x = g.uniform(15, 30) - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
        ps = g.uniform(1.0, 1.6)
        pairs.append(Pair(f"p{i}", "synthetic", DT, SiteGeometry(), t, ped_x=np.full(n, g.uniform(-3, 3)),
                          ped_y=g.uniform(-5, -3) + ps * t, ped_speed=np.full(n, ps),
                          ped_heading=np.zeros(n), veh_x=x, veh_y=np.zeros(n), veh_speed=v,
                          veh_heading=np.full(n, np.pi), meta=dict(meta)))
    write_set(make_set(pairs, "synthetic", DT), path)
    return path


# --------------------------------------------------------------------------- processes


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def node_ports() -> list[str]:
    """Every port a node listens on, chosen free (no defaults shared with other Ray instances)."""
    names = ("node-manager-port", "object-manager-port", "dashboard-agent-listen-port",
             "dashboard-agent-grpc-port", "runtime-env-agent-port", "metrics-export-port")
    return [f"--{n}={free_port()}" for n in names]


def session_members(sid: int) -> dict[int, str]:
    """pid -> command line (process title) of every process of session ``sid``.

    A node started by ``ray start`` in a session of its own: its GCS, raylet and agents are
    in its process group, but the raylet puts each Ray worker (a running task) in a process
    group of its own, in the same session; so a node is its session, not its group."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[3]) != sid or stat[0] == "Z":  # a zombie is dead already
                continue
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ")
            out[int(d.name)] = cmd.decode(errors="replace").strip()
        except (OSError, IndexError, ValueError):
            continue
    return out


def kill_session(p: subprocess.Popen, sig: int) -> list[int]:
    """``sig`` to the process group of ``p`` (a child started with start_new_session=True) and
    to every other process of its session (Ray workers, each in a group of its own), by PID."""
    members = session_members(p.pid)
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass
    for pid in members:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass
    return sorted(members)


def end_node(p: subprocess.Popen) -> None:
    """SIGTERM (``ray start --block`` stops its node), then SIGKILL whatever of its session is left."""
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=15)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            pass
    deadline = time.monotonic() + 10
    while session_members(p.pid) and time.monotonic() < deadline:
        kill_session(p, signal.SIGKILL)
        time.sleep(0.2)
    if p.poll() is None:
        p.wait(timeout=10)


def wait_nodes(address: str, n: int, timeout: float = 120.0) -> None:
    """Block until ``n`` nodes of the cluster at ``address`` are alive."""
    code = ("import ray, sys, time\n"
            f"ray.init(address={address!r}, log_to_driver=False)\n"
            f"t = time.monotonic() + {timeout}\n"
            f"while sum(x['Alive'] for x in ray.nodes()) < {n}:\n"
            "    assert time.monotonic() < t, ray.nodes()\n"
            "    time.sleep(0.5)\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=timeout + 60, capture_output=True)


class Cluster:
    """A head and a worker node on 127.0.0.1, children of this process."""

    def __init__(self, tmp: Path, head_cpus: int = 1, worker_cpus: int = 1,
                 private: Path | None = None) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.head_dir, self.worker_dir = str(tmp / "h"), str(tmp / "w")
        # Ray >= 2.5x refuses a cluster without an authentication token: one made for this
        # cluster, given to every node and to the drivers (os.environ: the study inherits it)
        token = tmp / "auth_token"
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
        os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
        os.environ.pop("RAY_AUTH_TOKEN", None)
        common = ["--block", "--node-ip-address=127.0.0.1", "--disable-usage-stats"]
        t0 = time.perf_counter()
        self.head = subprocess.Popen(
            [RAY, "start", "--head", f"--port={self.port}", f"--num-cpus={head_cpus}",
             "--include-dashboard=false", f"--dashboard-port={free_port()}",
             f"--ray-client-server-port={free_port()}",
             f"--temp-dir={self.head_dir}", *node_ports(), *common],
            stdout=open(tmp / "head.log", "wb"), stderr=subprocess.STDOUT, start_new_session=True)
        self.worker: subprocess.Popen | None = None
        try:
            deadline = time.monotonic() + 90
            while True:
                try:
                    socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                    break
                except OSError:
                    if self.head.poll() is not None or time.monotonic() > deadline:
                        log = (tmp / "head.log").read_text()[-2000:]
                        raise RuntimeError(f"head node did not start: {log}") from None
                    time.sleep(0.5)
            wait_nodes(self.address, 1)
            # private: the worker node sees its own empty folder at that path (a tmpfs in a mount
            # namespace of its own), as a machine would whose --out is on its local disk
            hide = ([] if private is None else
                    ["unshare", "-m", "--propagation", "private", "sh", "-c",
                     'mount -t tmpfs tmpfs "$0" && exec "$@"', str(private)])
            self.worker = subprocess.Popen(
                [*hide, RAY, "start", f"--address={self.address}", f"--num-cpus={worker_cpus}",
                 f"--temp-dir={self.worker_dir}", *node_ports(), *common],
                stdout=open(tmp / "worker.log", "wb"), stderr=subprocess.STDOUT, start_new_session=True)
            wait_nodes(self.address, 2)
        except BaseException:
            self.close()
            raise
        self.start_s = time.perf_counter() - t0

    def worker_tasks(self) -> dict[int, str]:
        """The worker node's Ray workers running a study task now (title ``ray::run_task``)."""
        assert self.worker is not None
        return {p: c for p, c in session_members(self.worker.pid).items() if c.startswith("ray::run_task")}

    def kill_worker(self) -> list[int]:
        """The machine is lost: SIGKILL to every process of the worker node at once."""
        assert self.worker is not None
        members = kill_session(self.worker, signal.SIGKILL)
        self.worker.wait(timeout=30)
        return members

    def worker_left(self) -> list[int]:
        return sorted(session_members(self.worker.pid)) if self.worker is not None else []

    def close(self) -> None:
        for p in (self.worker, self.head):
            if p is not None:
                end_node(p)


# --------------------------------------------------------------------------- the study


def study_args(a: argparse.Namespace, out: Path, *extra: str) -> list[str]:
    ev = [x for e in a.eval_data for x in ("--eval-data", e)]
    return [sys.executable, "-m", "fitting.study", "--data", a.data, "--variants", a.variants,
            "--profile", a.profile, *ev, "--out", str(out), *extra]


def finished_tasks(out: Path) -> dict[str, dict[str, Any]]:
    tasks = out / "tasks"
    docs = {}
    if tasks.is_dir():
        for d in tasks.iterdir():
            f = d / "task.json"
            if not d.name.endswith(".partial") and f.is_file():
                try:
                    docs[d.name] = json.loads(f.read_text())
                except (OSError, json.JSONDecodeError):
                    continue
    return docs


def planned(out: Path) -> list[str]:
    """The task ids of the study in ``out`` (its study.json; none before it is written)."""
    try:
        return list(json.loads((out / "study.json").read_text())["tasks"])
    except (OSError, ValueError, KeyError):
        return []


def partial_tasks(out: Path) -> list[str]:
    tasks = out / "tasks"
    return sorted(d.name[: -len(".partial")] for d in tasks.glob("*.partial")) if tasks.is_dir() else []


def task_of(pid: int, tasks: Path) -> str | None:
    """The study task a Ray worker process is running: the ``tasks/<id>.partial`` folder one of
    its open files is in (a training run keeps its tensorboard and CSV logs open), else None."""
    prefix = str(tasks) + os.sep
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return None
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith(prefix):
            first = target[len(prefix):].split(os.sep, 1)[0]
            if first.endswith(".partial"):
                return first[: -len(".partial")]
    return None


def run_with_a_lost_node(a: argparse.Namespace, cl: Cluster, out: Path, log: Path) -> dict[str, Any]:
    """The study through --ray-address; the worker node killed mid-study; re-run if it failed.

    The kill comes once ``--kill-after`` tasks are finished and the worker node is running a
    training task that has written its first checkpoint, so the retry on the head has a
    half-done task to resume (the other tasks are seconds long and redone whole)."""
    args = study_args(a, out, "--ray-address", cl.address)
    tasks = out / "tasks"
    t0, t0_wall = time.perf_counter(), time.time()
    with open(log, "wb") as lf:
        p = subprocess.Popen(args, stdout=lf, stderr=subprocess.STDOUT)
        worker_pids: set[int] = set()
        m: dict[str, Any] = {}
        deadline = time.monotonic() + a.timeout
        try:
            lost = None
            while lost is None:
                if p.poll() is not None:
                    raise RuntimeError(f"the study ended (exit {p.returncode}) before the node could be "
                                       f"killed; see {log}")
                if time.monotonic() > deadline:
                    raise RuntimeError("timed out waiting for a moment to kill the worker node")
                running = cl.worker_tasks()
                worker_pids |= set(running)
                done = finished_tasks(out)
                trains = [t for t in planned(out) if t.startswith("train-")]
                if trains and all(t in done for t in trains) and not a.any_task:
                    raise RuntimeError("every training task finished before the worker node ran one past "
                                       "its checkpoint with --kill-after / --worker-done tasks done: "
                                       "lower them, or give more --variants")
                on_worker = [t for t, d in done.items() if d.get("pid") in worker_pids]
                if len(done) >= a.kill_after and len(on_worker) >= a.worker_done:
                    for pid in running:
                        tid = task_of(pid, tasks)
                        ckpt = tasks / f"{tid}.partial" / "checkpoint"
                        if tid and tid.startswith("train-") and ckpt.is_dir():
                            lost = tid
                        elif a.any_task and lost is None:
                            time.sleep(1.0)  # into the task (past its imports)
                            lost = task_of(pid, tasks) or "(a task that keeps no file open)"
                time.sleep(0.05)
            m["lost_task"] = lost
            m["in_flight"] = partial_tasks(out)
            m["done_before_kill"] = sorted(finished_tasks(out))
            m["killed_pids"] = cl.kill_worker()
            m["kill_at_s"] = time.perf_counter() - t0
            worker_pids |= set(m["killed_pids"])
            rc = p.wait(timeout=a.timeout)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
    m["first_wall_s"] = time.perf_counter() - t0
    m["first_rc"] = rc
    m["leftovers"] = cl.worker_left()
    m["rerun"] = None
    if rc != 0:
        t1 = time.perf_counter()
        r = subprocess.run(args, capture_output=True, text=True, timeout=a.timeout)
        m["rerun"] = {"rc": r.returncode, "wall_s": time.perf_counter() - t1, "stderr": r.stderr[-3000:]}
    docs = finished_tasks(out)
    m["on_worker"] = sorted(t for t, d in docs.items() if d.get("pid") in worker_pids)
    m["on_head"] = sorted(t for t, d in docs.items() if d.get("pid") not in worker_pids)
    m["lost_doc"] = docs.get(lost, {})
    m["lost_finished_at_s"] = os.path.getmtime(tasks / lost / "task.json") - t0_wall if lost in docs else None
    m["partial_left"] = partial_tasks(out)
    st = json.loads((out / "study.json").read_text())
    m["statuses"] = {k: v["status"] for k, v in st["tasks"].items()}
    return m


def run_with_a_local_disk(a: argparse.Namespace, work: Path) -> bool:
    """The study on a cluster whose worker node has --out on its own disk, not shared: the
    study must end with exit 1 and a task failed naming --out (not "done", not exit 2)."""
    out = work / "local_disk"
    out.mkdir()
    ray_tmp = Path(tempfile.mkdtemp(prefix="rc", dir="/tmp"))
    cl = Cluster(ray_tmp, private=out)
    try:
        t0 = time.perf_counter()
        r = subprocess.run(study_args(a, out, "--ray-address", cl.address), capture_output=True,
                           text=True, timeout=a.timeout)
        wall = time.perf_counter() - t0
    finally:
        cl.close()
        shutil.rmtree(ray_tmp, ignore_errors=True)
    st = json.loads((out / "study.json").read_text()) if (out / "study.json").is_file() else {"tasks": {}}
    named = {k: v["error"] for k, v in st["tasks"].items()
             if v["status"] == "failed" and "--out must be on storage" in v.get("error", "")}
    counts = {s: sum(v["status"] == s for v in st["tasks"].values()) for s in ("done", "failed", "skipped")}
    print(f"worker node with --out on its own disk: exit {r.returncode}, {wall:.1f} s, {counts}; "
          f"failed naming --out: {', '.join(named) or '-'}")
    for k, e in list(named.items())[:1]:
        print(f"  {k}: {e}")
    if r.returncode != 1 or not named:
        print(r.stderr[-3000:], file=sys.stderr)
    return r.returncode == 1 and bool(named) and (out / "REPORT.md").is_file()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="canonical CSV (default: synthetic, as tests/test_study.py)")
    ap.add_argument("--eval-data", action="append", default=None, metavar="NAME=PATH")
    ap.add_argument("--variants", default="NC,VMC")
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--kill-after", type=int, default=3, help="finished tasks before the worker node dies")
    ap.add_argument("--worker-done", type=int, default=0,
                    help="tasks the worker node must have finished before it dies (their outputs must "
                         "survive it; with 0 it may die in its first task)")
    ap.add_argument("--any-task", action="store_true",
                    help="kill in whatever task the worker node runs (1 s into it), not only in a "
                         "training past its checkpoint")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per study run")
    ap.add_argument("--out", default=None, help="working folder (default: a new one under /tmp)")
    ap.add_argument("--keep", action="store_true", help="keep the working folder")
    ap.add_argument("--reuse-reference", action="store_true",
                    help="with --out: keep OUT/reference from an earlier run of the same settings")
    ap.add_argument("--local-disk", action="store_true",
                    help="also run the study once with the worker node's --out on a disk of its own "
                         "(a mount namespace; needs root): it must fail naming --out")
    a = ap.parse_args(argv)
    work = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="rc", dir="/tmp"))
    work.mkdir(parents=True, exist_ok=True)
    keep_ref = a.reuse_reference and (work / "reference" / "results.json").is_file()
    for d in ("cluster", "local_disk") if keep_ref else ("reference", "cluster", "local_disk"):
        shutil.rmtree(work / d, ignore_errors=True)
    if a.data is None:
        a.data = str(write_synthetic(work / "main.csv", 6, 0))
        if a.eval_data is None:
            a.eval_data = [f"other={write_synthetic(work / 'other.csv', 4, 1)}"]
    a.eval_data = a.eval_data or []
    os.chdir(ROOT)  # the drivers, the nodes and their workers import the project from this checkout
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])

    if keep_ref:
        print(f"reference: reused {work / 'reference'}")
    else:
        t0 = time.perf_counter()
        r = subprocess.run(study_args(a, work / "reference", "--cpus", "2"), capture_output=True, text=True,
                           timeout=a.timeout)
        ref_s = time.perf_counter() - t0
        if r.returncode != 0:
            print(f"reference study failed ({r.returncode}):\n{r.stderr[-3000:]}", file=sys.stderr)
            return 1
        n_tasks = len(json.loads((work / "reference" / "study.json").read_text())["tasks"])
        print(f"reference (local runtime, 2 CPUs, uninterrupted): {n_tasks} tasks, {ref_s:.1f} s")

    ray_tmp = Path(tempfile.mkdtemp(prefix="rc", dir="/tmp"))  # short: Ray's socket paths
    cl = Cluster(ray_tmp)
    try:
        print(f"cluster at {cl.address}: head pid {cl.head.pid} (1 CPU), worker pid "
              f"{cl.worker.pid if cl.worker else None} (1 CPU), up in {cl.start_s:.1f} s")
        m = run_with_a_lost_node(a, cl, work / "cluster", work / "cluster.log")
    finally:
        cl.close()
        shutil.rmtree(ray_tmp, ignore_errors=True)

    print(f"worker node lost at {m['kill_at_s']:.1f} s: SIGKILL to its {len(m['killed_pids'])} processes "
          f"while it ran {m['lost_task']}; {len(m['done_before_kill'])} tasks finished before, in flight: "
          f"{', '.join(m['in_flight'])}")
    ld = m["lost_doc"]
    if ld:
        after = m["lost_finished_at_s"] - m["kill_at_s"]
        print(f"{m['lost_task']} finished on the head at {m['lost_finished_at_s']:.1f} s ({after:.1f} s "
              f"after the kill), attempts {ld.get('attempts')}, result {json.dumps(ld.get('result'))}")
    print(f"first run: exit {m['first_rc']}, {m['first_wall_s']:.1f} s; worker-node processes left "
          f"after the kill: {len(m['leftovers'])}")
    if m["rerun"] is not None:
        print(f"re-run: exit {m['rerun']['rc']}, {m['rerun']['wall_s']:.1f} s")
    print(f"tasks that finished on the worker node: {len(m['on_worker'])} "
          f"({', '.join(m['on_worker']) or '-'}); on the head: {len(m['on_head'])}; "
          f"statuses in study.json: {sorted(set(m['statuses'].values()))}")
    ref_b = (work / "reference" / "results.json").read_bytes()
    got = work / "cluster" / "results.json"
    same = got.is_file() and got.read_bytes() == ref_b
    finished = (m["first_rc"] == 0 or (m["rerun"] or {}).get("rc") == 0) and not m["partial_left"]
    print(f"study finished: {finished}; .partial left: {m['partial_left'] or 'none'}; "
          f"results.json byte-identical to the reference: {same}")
    if m["rerun"] is not None and m["rerun"]["rc"] != 0:
        print(m["rerun"]["stderr"], file=sys.stderr)
    refused = run_with_a_local_disk(a, work) if a.local_disk else True
    if not a.keep and not a.out:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if same and finished and refused else 1


if __name__ == "__main__":
    raise SystemExit(main())
