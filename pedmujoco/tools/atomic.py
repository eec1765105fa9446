"""Atomic file output: write beside the target, then rename.

Why: a run that is killed mid-write must leave either the old file or the new one,
never half of one (the brief: "outputs are written to a temporary file and renamed").
``os.replace`` is atomic on one file system, so the temporary file lives in the
target's own folder.

``tempfile.mkstemp`` creates its file with mode 0600; before the rename the file gets
the mode an ordinary ``open(path, "w")`` would give it (``0666 & ~umask``), or the mode
of the file it replaces, so outputs are readable as the user's umask intends.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def current_umask() -> int:
    """The process umask (``os.umask`` can only be read by setting it, so set it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def output_mode(target: Path) -> int:
    """Mode for a file about to be written at ``target``: the replaced file's mode,
    else ``0666 & ~umask`` (what ``open(..., "w")`` creates)."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        return 0o666 & ~current_umask()


def _temp_beside(target: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix or ".tmp",
                               dir=target.parent)
    os.close(fd)
    return Path(tmp)


def _set_mode(tmp: Path, target: Path) -> None:
    if tmp.is_file():  # a block may have replaced the file by a folder: leave that alone
        os.chmod(tmp, output_mode(target))


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so libraries that pick a
    format from the suffix still do); rename it onto ``path`` if the block succeeds,
    delete it if the block raises."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_beside(target)
    try:
        yield tmp
        _set_mode(tmp, target)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_many(files: Mapping[str | os.PathLike[str], bytes]) -> None:
    """Write several files as one unit (e.g. a data set's CSV and its meta.json).

    All contents go to temporary files first; then each is renamed into place. If a
    rename fails, the files already renamed are put back as they were (the old file,
    or no file), so an error never leaves one file of the set new and another old.
    A hard kill between two renames (microseconds) is the one case not covered.
    """
    targets = [Path(p) for p in files]
    temps: list[Path] = []
    backups: dict[Path, Path | None] = {}  # target -> hard link to its old contents
    done: list[Path] = []
    try:
        for target, data in zip(targets, files.values(), strict=True):
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = _temp_beside(target)
            temps.append(tmp)
            tmp.write_bytes(data)
            _set_mode(tmp, target)
        for target in targets:
            backups[target] = None
            if target.is_file():
                bak = _temp_beside(target)
                os.unlink(bak)
                try:
                    os.link(target, bak)
                except OSError:  # no hard links on this file system
                    shutil.copy2(target, bak)
                backups[target] = bak
        for target, tmp in zip(targets, temps, strict=True):
            os.replace(tmp, target)
            done.append(target)
    except BaseException:
        for target in done:  # roll back what was already renamed
            old = backups.get(target)
            if old is not None:
                os.replace(old, target)
            else:
                os.unlink(target)
        raise
    finally:
        for p in [*temps, *(b for b in backups.values() if b is not None)]:
            if os.path.lexists(p):
                os.unlink(p)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Pretty, key-sorted JSON with a final newline."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")
