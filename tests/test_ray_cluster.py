"""The study on a multi-node Ray cluster (issue 30, item 22): the fast parts.

The whole scenario (a head and a worker node started with ``ray start``, the smoke study
through ``--ray-address``, the worker node SIGKILLed mid-study, results.json compared with
an uninterrupted run; a worker node whose ``--out`` is on its own disk) takes 3-6 minutes:
``python bench/ray_cluster.py --local-disk`` (docs/study.md, "Running on a real cluster").
Here: the driver's check that a task's published folder is visible to it, and how the
bench ends a node (its session, whose Ray workers each sit in a process group of their own).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fitting.study import graph

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import ray_cluster  # noqa: E402


def _publish(tasks: Path, tid: str) -> None:
    (tasks / tid).mkdir(parents=True)
    (tasks / tid / "task.json").write_text(json.dumps({"id": tid, "wall_s": 1.0, "cpu_s": 1.0}))


def test_a_task_published_on_another_nodes_disk_fails_naming_out(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Before: the task was 'done', its dependants failed elsewhere with '... is not a folder'
    and the report ended in exit 2, 'No such file or directory: .../progress.csv'."""
    monkeypatch.setattr(graph, "VISIBLE_S", 0.3)
    t0 = time.monotonic()
    with pytest.raises(FileNotFoundError) as e:
        graph._published_here(tmp_path, "train-VMC-s0", {"host": "node2", "pid": 77})
    msg = str(e.value)
    assert "--out must be on storage that every Ray node shares" in msg
    assert "node2" in msg and str(tmp_path / "train-VMC-s0") in msg
    assert time.monotonic() - t0 >= 0.3  # it waited (a shared file system's caches) first


def test_a_published_folder_that_shows_late_is_waited_for(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(graph, "VISIBLE_S", 10.0)
    _publish(tmp_path, "bc-s0")
    graph._published_here(tmp_path, "bc-s0", {})  # there: returns at once
    th = threading.Timer(0.6, _publish, (tmp_path, "fit-NC-s0"))
    th.start()
    t0 = time.monotonic()
    graph._published_here(tmp_path, "fit-NC-s0", {})  # appears after 0.6 s (NFS attribute cache)
    assert 0.5 < time.monotonic() - t0 < 5
    th.join()


def test_ending_a_node_ends_the_processes_in_process_groups_of_their_own() -> None:
    """A raylet puts each Ray worker in a process group of its own, in the node's session:
    killing ``ray start``'s group alone leaves the task running. The bench ends the session."""
    code = ("import os, subprocess, sys, time\n"
            "w = subprocess.Popen([sys.executable, '-c', 'import os, time; os.setpgid(0, 0); "
            "time.sleep(60)'])\n"
            "print(w.pid, flush=True)\n"
            "time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        assert p.stdout is not None
        child = int(p.stdout.readline())
        deadline = time.monotonic() + 10
        while os.getpgid(child) == p.pid and time.monotonic() < deadline:  # until it left the group
            time.sleep(0.05)
        assert os.getpgid(child) == child and os.getsid(child) == p.pid
        assert set(ray_cluster.session_members(p.pid)) == {p.pid, child}
        killed = ray_cluster.kill_session(p, signal.SIGKILL)
        assert set(killed) == {p.pid, child}
        p.wait(timeout=10)
        deadline = time.monotonic() + 10
        while ray_cluster.session_members(p.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ray_cluster.session_members(p.pid) == {}
    finally:
        if p.poll() is None:
            ray_cluster.kill_session(p, signal.SIGKILL)
            p.wait()
