"""Where the study's tasks live on disk, and how one runs restart-safely.

``DIR/tasks/<id>.partial/`` is a task's working folder while it runs (checkpoints of
training and fits go there); when the task function returns, ``task.json`` (settings,
result, wall and CPU time) is written into it and the folder is renamed to
``DIR/tasks/<id>/`` in one ``os.replace``. So a task folder without ``.partial``
is finished and complete, a killed task leaves only a ``.partial`` folder, and a
re-run picks that up (the task functions resume from their checkpoints).
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from pedmujoco.atomic import atomic_write_json

TASK_JSON = "task.json"
PARTIAL = ".partial"
ATTEMPTS = "attempts.txt"  # in the .partial folder: starts of the task, retries included


def final_dir(tasks: Path, task_id: str) -> Path:
    return tasks / task_id


def finished(tasks: Path, task_id: str) -> dict[str, Any] | None:
    """The ``task.json`` of a finished task, else None."""
    f = final_dir(tasks, task_id) / TASK_JSON
    if not f.is_file():
        return None
    return dict(json.loads(f.read_text(encoding="utf-8")))


def attempts_so_far(tasks: Path, task_id: str) -> int:
    """How often the task was started in its current ``.partial`` folder (0: never)."""
    f = tasks / f"{task_id}{PARTIAL}" / ATTEMPTS
    try:
        return int(f.read_text().strip())
    except (OSError, ValueError):
        return 0


def execute(tasks: str, task_id: str, kind: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Run one task in its ``.partial`` folder, then publish it; returns its ``task.json``.

    Idempotent: a task already published (an earlier attempt finished but its answer was
    lost with a killed driver) is not run again."""
    # the project's whole stack (torch, SB3, MuJoCo): imported in the worker that runs a task
    from fitting.study_tasks import CLEANUP, TASKS

    root = Path(tasks)
    done = finished(root, task_id)
    if done is not None:
        return done
    work = root / f"{task_id}{PARTIAL}"
    work.mkdir(parents=True, exist_ok=True)
    attempts = attempts_so_far(root, task_id) + 1  # Ray's retries land here too
    (work / ATTEMPTS).write_text(f"{attempts}\n")
    w0, c0 = time.perf_counter(), time.process_time()
    result = TASKS[kind](work, settings)
    doc = {"id": task_id, "kind": kind, "settings": settings, "result": result, "attempts": attempts,
           "wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
           "host": socket.gethostname(), "pid": os.getpid(),
           "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_json(work / TASK_JSON, doc)
    os.replace(work, final_dir(root, task_id))
    if kind in CLEANUP:
        CLEANUP[kind](final_dir(root, task_id))
    return doc
