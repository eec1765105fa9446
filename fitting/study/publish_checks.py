"""Everything ``fitting.study.publish`` checks before it writes anything.

Why a module of its own: an error must leave the file system as it was, so every check
runs first and writes nothing: the study finished (every task of study.json, and every
task the models come from) with every file to copy present; each destination new or
empty, or with ``--replace`` a folder publish wrote (its marker, ``MARKER`` or README.md's
last line, listing every file there); never the study, the working folder or a folder
holding either. The marker is defined here because the checks are what reads it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pedmujoco.tools.destinations import nearest_existing

RUN_FILES = ("pedestrian.zip", "vehicle.zip", "config.json", "progress.csv", "eval.csv")
FIT_FILES = ("result.json", "fit.json")
BC_FILES = ("bc.json", "bc_state.pt", "losses.csv")
REPORT_FILES = ("REPORT.md", "results.json", "study.json")
MARKER = ".study_publish.json"
"""The report's marker file; the models' marker is the last line of their README.md."""
WRITER = "fitting.study_publish"
"""The name a marker gives its writer: the command's (every committed folder carries it)."""
WRITERS = (WRITER, "fitting.study.publish")
"""Names a marker may give: the library's module path too, which the code wrote for a few
days after the layout change (issue 29) while the committed folders kept the command's."""
README_MARK = f"<!-- {WRITER} marker: "
FINISHED = ("done", "reused")
FLAG = {"report": "--report", "models": "--models"}


class PublishError(ValueError):
    """A study folder that cannot be published (names the file) or a bad destination."""


def read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PublishError(f"{path}: missing (is this a finished study folder?)") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PublishError(f"{path}: not readable JSON ({e})") from None
    if not isinstance(doc, dict):
        raise PublishError(f"{path}: not a study file (a JSON object expected)")
    return doc


def _model_name(base: str, seed: int, first: int) -> str:
    return base if seed == first else f"{base}-s{seed}"


def _listing(folder: Path) -> set[str]:
    """Every file (and symbolic link) under ``folder``, as POSIX paths relative to it."""
    out: set[str] = set()
    def unreadable(e: OSError) -> None:
        raise e  # a folder whose listing is unknown is never deleted

    for d, dirs, files in os.walk(folder, onerror=unreadable):
        rel = Path(d).relative_to(folder)
        out.update((rel / n).as_posix() for n in files + [x for x in dirs if (Path(d) / x).is_symlink()])
    return out


def _read_marker(folder: Path) -> dict[str, Any] | None:
    """The marker publish wrote into ``folder`` (report: ``MARKER``; models: README.md's
    last line), or None when there is none or it is unreadable."""
    try:
        if (folder / MARKER).is_file():
            m = json.loads((folder / MARKER).read_text(encoding="utf-8"))
        else:
            last = (folder / "README.md").read_text(encoding="utf-8").rstrip().rsplit("\n", 1)[-1]
            marks = (f"<!-- {w} marker: " for w in WRITERS)
            mark = next((m for m in marks if last.startswith(m)), None)
            if mark is None or not last.endswith(" -->"):
                return None
            m = json.loads(last[len(mark):-4])
    except (OSError, ValueError):
        return None
    ok = (isinstance(m, dict) and m.get("written_by") in WRITERS and m.get("kind") in FLAG
          and isinstance(m.get("files"), list))
    return m if ok else None


def marker_doc(kind: str, files: Sequence[str]) -> dict[str, Any]:
    return {"written_by": WRITER, "kind": kind, "files": sorted(files)}


def _check_ours(folder: Path, kind: str, where: str) -> None:
    """``folder`` may be deleted: publish wrote it (its marker, of this ``kind``) and it
    holds no file the marker does not list."""
    keep = "nothing was written or removed"
    if folder.is_symlink() or not folder.is_dir():
        raise PublishError(f"{where}: is not a folder fitting.study.publish wrote; {keep}. Move it away")
    m = _read_marker(folder)
    if m is None:
        raise PublishError(f"{where}: not written by fitting.study.publish (no marker: {MARKER}, or the "
                           f"last line of README.md); {keep}. Move it away or choose another folder")
    if m["kind"] != kind:
        raise PublishError(f"{where}: is a folder published with {FLAG[m['kind']]}, not {FLAG[kind]}; {keep}")
    extra = sorted(_listing(folder) - set(map(str, m["files"])))
    if extra:
        more = f" and {len(extra) - 3} more" if len(extra) > 3 else ""
        raise PublishError(f"{where}: holds files not written by fitting.study.publish: "
                           f"{', '.join(extra[:3])}{more}; {keep}. Move them away to replace it")


def check_dest(given: str, kind: str, study: Path, replace: bool) -> Path:
    """The absolute destination for ``--report``/``--models`` ``given``, checked: not the
    study (nor inside or holding it), not the working folder (nor holding it), new or
    empty, or with ``replace`` a folder publish wrote; its ``.partial``/``.old`` siblings
    absent or publish's own; its parent writable."""
    where, dest = f"{FLAG[kind]} {given}", Path(os.path.abspath(given))
    real, s, cwd = dest.resolve(), study.resolve(), Path.cwd().resolve()
    if real == s or real in s.parents or s in real.parents:
        raise PublishError(f"{where}: is the study folder, holds it or is inside it ({study}); publish "
                           "outside the study; nothing was written")
    if real == cwd or real in cwd.parents:
        raise PublishError(f"{where}: is the working folder (or holds it); name a new folder for the "
                           "output; nothing was written")
    if dest.is_symlink():
        raise PublishError(f"{where}: is a symbolic link; name the folder itself; nothing was written")
    if dest.exists() and not dest.is_dir():
        raise PublishError(f"{where}: exists and is not a folder; nothing was written")
    if dest.is_dir() and any(dest.iterdir()):
        if not replace:
            raise PublishError(f"{where}: folder is not empty; nothing was written or removed (--replace "
                               "replaces a folder an earlier fitting.study.publish wrote)")
        _check_ours(dest, kind, where)
    for sib in (dest.with_name(dest.name + ".partial"), dest.with_name(dest.name + ".old")):
        if sib.exists() or sib.is_symlink():
            _check_ours(sib, kind, f"{where}: {sib} (publish writes through DEST.partial and DEST.old)")
    place = nearest_existing(dest.parent)
    if not os.access(place, os.W_OK | os.X_OK):
        raise PublishError(f"{where}: folder {place} is not writable; nothing was written")
    return dest


def sources(study: Path, state: dict[str, Any]) -> tuple[dict[str, Path], dict[str, Path], list[Any]]:
    """Every file to publish, checked: the report's (relative path -> source) and the
    models' (and the models' README entries). Every task of study.json and every task the
    models come from must be finished, every source file present."""
    sj = study / "study.json"
    tasks, st = state.get("tasks"), state.get("settings") or {}
    try:
        variants = [str(v) for v in st["variants"]]
        seeds = [int(s) for s in st["seeds"]]
    except (KeyError, TypeError, ValueError):
        raise PublishError(f"{sj}: no readable settings.variants and settings.seeds") from None
    if not seeds or not isinstance(tasks, dict):
        raise PublishError(f"{sj}: no settings.seeds or no tasks")
    runs = [(v, s) for v in variants for s in seeds]
    needed = [t for v, s in runs for t in (f"train-{v}-s{s}", f"fit-{v}-s{s}")] + [f"bc-s{s}" for s in seeds]
    for tid in [*needed, *tasks]:
        rec = tasks.get(tid)
        status = rec.get("status") if isinstance(rec, dict) else None
        if status not in FINISHED or not (study / "tasks" / tid).is_dir():
            raise PublishError(f"{sj}: task {tid} is {status or 'absent'}"
                               f"{'' if status in FINISHED else ', not finished'}"
                               f"{' but its folder is missing' if status in FINISHED else ''}; publish a "
                               "finished study; nothing was written")
    report = {n: study / n for n in REPORT_FILES}
    report.update({f"figures/{f.name}": f for f in sorted((study / "figures").glob("*.png"))})
    models: dict[str, Path] = {}
    entries, tdir = [], study / "tasks"
    for v, s in runs:
        d, run, fit = _model_name(v, s, seeds[0]), tdir / f"train-{v}-s{s}", tdir / f"fit-{v}-s{s}"
        models.update({f"{d}/{n}": run / n for n in RUN_FILES})
        models.update({f"{d}/{n}": fit / n for n in FIT_FILES})
        entries.append((d, v, s, f"train-{v}-s{s}, fit-{v}-s{s}"))
    for s in seeds:
        d = _model_name("BC", s, seeds[0])
        models.update({f"{d}/{n}": tdir / f"bc-s{s}" / n for n in BC_FILES})
        entries.append((d, "BC", s, f"bc-s{s}"))
    for src in [*report.values(), *models.values()]:
        if not src.is_file():
            raise PublishError(f"{src}: missing; nothing was written")
    return report, models, entries
