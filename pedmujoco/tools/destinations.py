"""Output destinations checked before any work: a folder output must be new or empty, and
every output's place must be writable.

Why one module: every command that writes (rendering, training, BC, evaluation,
fitting, plotting) must refuse the same cases with the same words before it spends
minutes of work, and none may delete what a folder already holds (issue 12, item 1:
``--frames .`` once emptied the working directory). The lowest layer, so all can use it.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


class DestinationError(ValueError):
    """An output path that would overwrite something, or cannot be written; names the path."""


def nearest_existing(path: Path) -> Path:
    """``path`` itself or its closest ancestor that exists (where a new output would be created)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable(path: str | os.PathLike[str], what: str) -> None:
    """``path`` (a file or folder to write, existing or not) can be created or written there.

    Checked with ``os.access`` on the folder that would hold it; as root every folder is
    writable, which ``os.access`` reports too (tests simulate the answer)."""
    p = Path(path)
    place = nearest_existing(p)
    if place == Path(os.path.abspath(p)) and not place.is_dir():
        place = place.parent  # an existing file is replaced in its folder
    if not os.access(place, os.W_OK | os.X_OK):
        raise DestinationError(f"{what} {p}: folder {place} is not writable; nothing was written")


def check_new_or_empty_dir(path: str | os.PathLike[str], what: str) -> Path:
    """A folder output must be new or empty: a folder holding anything is refused and left
    untouched, and so is the working folder or one of its ancestors (``--frames .``),
    which an output would have to replace. Returns the path."""
    p = Path(path)
    absolute = Path(os.path.abspath(p))
    cwd = Path(os.path.abspath(os.getcwd()))
    if absolute == cwd or absolute in cwd.parents:
        raise DestinationError(f"{what} {p}: is the working folder (or holds it); name a new "
                               "folder for the output; nothing was written")
    if p.exists() and not p.is_dir():
        raise DestinationError(f"{what} {p}: exists and is not a folder; nothing was written")
    if p.is_dir() and any(p.iterdir()):
        raise DestinationError(f"{what} {p}: folder is not empty; nothing was written or removed. "
                               "Choose a new or empty folder")
    return p


def check_out_folder(path: str | os.PathLike[str], what: str, resume: bool | None = None) -> Path:
    """An output folder checked before any work: new or empty, and writable.

    ``resume`` for commands that continue in their folder: False refuses a non-empty one
    and says ``--resume`` continues it; True accepts it, and says so when there is nothing
    to continue (it starts from scratch). None: the command has no ``--resume``."""
    p = Path(path)
    if resume:
        if not p.is_dir() or not any(p.iterdir()):
            print(f"note: --resume: {p} holds nothing to continue; starting from scratch", file=sys.stderr)
    else:
        try:
            check_new_or_empty_dir(p, what)
        except DestinationError as e:
            hint = "; use --resume to continue what it holds" if resume is False else ""
            raise DestinationError(f"{e}{hint}") from None
    check_writable(p, what)
    return p


def check_resume_context(folder: Path, records: Sequence[str], context: Mapping[str, Any],
                         what: str = "--resume") -> None:
    """A folder resumed must hold the job these arguments describe: every record file in it
    (JSON with a ``"context"`` object) agrees with ``context`` on the keys both have.

    Why: ``fitting.fit --resume`` of a parameter-less NC run into a VMC fit's folder once
    overwrote its result.json and fit.json while checkpoint.json stayed VMC's. A missing or
    unreadable record is skipped (its own reader names a corrupt one); a differing one is a
    DestinationError naming the file and each differing key, before anything is written."""
    now = json.loads(json.dumps(dict(context)))
    for name in records:
        f = folder / name
        try:
            had = dict(json.loads(f.read_text(encoding="utf-8"))["context"])
        except (OSError, ValueError, TypeError, KeyError):
            continue
        diff = [f"{k} {had[k]!r}, not {now[k]!r}" for k in now if k in had and had[k] != now[k]]
        if diff:
            raise DestinationError(f"{what}: {f} is another job's ({'; '.join(diff)}); nothing was "
                                   "written. Resume with the arguments it was made with, or give a "
                                   "new --out")
