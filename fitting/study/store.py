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
import shutil
import socket
import sys
import time
from pathlib import Path
from typing import Any

from pedmujoco.tools.atomic import atomic_write_json, atomic_write_text

TASK_JSON = "task.json"
PARTIAL = ".partial"
#: Beside the task's folder (``DIR/tasks/<id>.attempts``): starts of the task, Ray's retries
#: included. Not inside it: a training that starts afresh clears its folder, and the count
#: went with it (issue 30, item 19).
ATTEMPTS = ".attempts"
OLD_ATTEMPTS = "attempts.txt"  # inside the .partial folder, before issue 30
#: Files a finished task of a kind holds besides its JSON, which its dependants load: a study
#: folder copied back after a machine's shutdown once came with finished trainings but without
#: their policies' zips, and the fits on them would have failed hours later.
OUTPUTS: dict[str, tuple[str, ...]] = {"train": ("pedestrian.zip", "vehicle.zip"),
                                       "bc": ("bc_state.pt",)}


def final_dir(tasks: Path, task_id: str) -> Path:
    return tasks / task_id


def _read_json(f: Path) -> dict[str, Any]:
    """A JSON object, or ValueError naming the file and what is wrong with it."""
    try:
        doc = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{f}: unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{f}: unreadable (not a JSON object)")
    return doc


def finished(tasks: Path, task_id: str) -> dict[str, Any] | None:
    """The ``task.json`` of a finished task, else None (also when it cannot be read:
    :func:`damage` names the file, and the driver has the task run again)."""
    f = final_dir(tasks, task_id) / TASK_JSON
    if not f.is_file():
        return None
    try:
        doc = _read_json(f)
    except ValueError:
        return None
    return doc if all(k in doc for k in ("wall_s", "cpu_s")) else None


def damage(tasks: Path, task_id: str) -> list[str]:
    """What is wrong with a published task's folder: its ``task.json`` or any other JSON
    file in it (a result, a table, scores: what the report and the dependants read) that
    does not parse, or a file of ``OUTPUTS`` of its kind that is missing, each named with its
    path. Empty when the task is whole or was never published. A truncated JSON object never
    parses, so a cut-off file is always found."""
    d = final_dir(tasks, task_id)
    if not d.is_dir():
        return []
    out = []
    if not (d / TASK_JSON).is_file():
        out.append(f"{d / TASK_JSON}: missing")
    for f in sorted(d.rglob("*.json")):
        try:
            doc = _read_json(f)
        except ValueError as e:
            out.append(str(e))
            continue
        if f.name == TASK_JSON and f.parent == d:
            if not all(k in doc for k in ("wall_s", "cpu_s")):
                out.append(f"{f}: unreadable (no wall_s / cpu_s)")
            out += [f"{d / name}: missing" for name in OUTPUTS.get(str(doc.get("kind")), ())
                    if not (d / name).is_file()]
    return out


def unpublish(tasks: Path, task_id: str) -> None:
    """Turn a damaged published task back into an unfinished one, so it runs again: its
    folder becomes ``<id>.partial`` (what it holds is what a retry would find: a fit
    resumes from its checkpoint) and the JSON files that do not parse are removed, so the
    task writes them anew instead of tripping over them."""
    d, work = final_dir(tasks, task_id), tasks / f"{task_id}{PARTIAL}"
    if work.exists():  # by hand only (a publication removes it): the published one is newer
        shutil.rmtree(work)
    os.replace(d, work)
    for f in sorted(work.rglob("*.json")):
        try:
            _read_json(f)
        except ValueError:
            f.unlink()


def whole(tasks: Path, task_id: str) -> dict[str, Any] | None:
    """The ``task.json`` of a finished task none of whose JSON files is damaged, else None."""
    doc = finished(tasks, task_id)
    return doc if doc is not None and not damage(tasks, task_id) else None


def repair(tasks: Path, task_ids: list[str], write: bool) -> None:
    """Name (``note:`` lines) every published task whose task.json or output JSON does not
    parse; when ``write``, turn it back into an unfinished task so this run does it again
    (a truncated file once gave a raw JSONDecodeError, or reused tasks and a traceback in
    the report: issue 30, item 9)."""
    for tid in task_ids:
        problems = damage(tasks, tid)
        if problems:
            what = "the task runs again" if write else "counted as not finished"
            print(f"note: task {tid}: {'; '.join(problems)}; {what}", file=sys.stderr)
            if write:
                unpublish(tasks, tid)


def attempts_so_far(tasks: Path, task_id: str) -> int:
    """How often the task was started since it last finished (0: never)."""
    for f in (tasks / f"{task_id}{ATTEMPTS}", tasks / f"{task_id}{PARTIAL}" / OLD_ATTEMPTS):
        try:
            return int(f.read_text().strip())
        except (OSError, ValueError):
            continue
    return 0


def execute(tasks: str, task_id: str, kind: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Run one task in its ``.partial`` folder, then publish it; returns its ``task.json``.

    Idempotent: a task already published (an earlier attempt finished but its answer was
    lost with a killed driver) is not run again."""
    # the project's whole stack (torch, SB3, MuJoCo): imported in the worker that runs a task
    from fitting.study.tasks import CLEANUP, TASKS

    root = Path(tasks)
    done = finished(root, task_id)
    if done is not None:
        return done
    if final_dir(root, task_id).is_dir():  # published, but its task.json does not parse
        unpublish(root, task_id)
    work = root / f"{task_id}{PARTIAL}"
    work.mkdir(parents=True, exist_ok=True)
    attempts = attempts_so_far(root, task_id) + 1  # Ray's retries land here too
    atomic_write_text(root / f"{task_id}{ATTEMPTS}", f"{attempts}\n")
    w0, c0 = time.perf_counter(), time.process_time()
    result = TASKS[kind](work, settings)
    doc = {"id": task_id, "kind": kind, "settings": settings, "result": result, "attempts": attempts,
           "wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
           "host": socket.gethostname(), "pid": os.getpid(),
           "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    atomic_write_json(work / TASK_JSON, doc)
    os.replace(work, final_dir(root, task_id))
    (root / f"{task_id}{ATTEMPTS}").unlink(missing_ok=True)  # counted in task.json now
    if kind in CLEANUP:
        CLEANUP[kind](final_dir(root, task_id))
    return doc
