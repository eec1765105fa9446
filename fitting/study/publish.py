"""Publish a finished study: its report beside the code, its models in a loadable layout.

``python -m fitting.study_publish STUDY_DIR --report docs/results/NAME --models models/NAME``

Why a command: a study folder is hundreds of MB (tensorboard logs, every fold's fit,
convergence plots); what a reader needs is the report, the numbers and the models the
report was made from, small enough to commit and laid out so that
``fitting.evaluate --model VMC=models/NAME/VMC --fit VMC=models/NAME/VMC/result.json``
reproduces the report's evaluation. Nothing here computes a result: every file is copied
from the study's finished tasks.

Layout written:

- ``REPORT`` folder: ``REPORT.md``, ``results.json``, ``study.json`` (settings and every
  task's wall/CPU time), ``figures/*.png`` (re-encoded smaller above ``--max-png-kb``) and
  the marker ``.study_publish.json``.
- ``MODELS`` folder: per variant ``V`` the run of the study's first seed in ``V/`` and of
  seed ``s`` in ``V-s<s>/`` (``pedestrian.zip`` and ``vehicle.zip``, SB3 policies without
  replay buffers; ``config.json``; ``progress.csv``, ``eval.csv``; the all-pairs fit's
  ``result.json`` and ``fit.json``); BC of all pairs in ``BC/`` and ``BC-s<s>/``; a
  generated ``README.md`` with the commands that load them, whose last line is the marker.

Why a marker: ``--replace`` deletes a folder, so it must know the folder is one an earlier
publish wrote and holds nothing else (issue 30: ``--replace`` once deleted the study's
tasks, its parent, the working folder). The marker names the kind (report or models) and
every file publish wrote there; a folder without it, of the other kind or holding any
other file is refused and kept, and so are ``DEST.partial`` and ``DEST.old`` siblings that
publish did not leave. The study, a folder inside or holding it, the working folder or
one holding it, and the same folder for both outputs are refused outright.

Everything is checked before anything is written (every task finished, every file to copy
present, every destination): an error leaves the file system as it was. Each destination
is written into ``DEST.partial`` (marker first) and renamed into place; an old destination
is renamed aside as ``DEST.old`` and removed after the new one is in place, so a crash
leaves the old or the new, never half, and its leftovers carry the marker.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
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
README_MARK = "<!-- fitting.study.publish marker: "
FINISHED = ("done", "reused")
FLAG = {"report": "--report", "models": "--models"}


class PublishError(ValueError):
    """A study folder that cannot be published (names the file) or a bad destination."""


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PublishError(f"{path}: missing (is this a finished study folder?)") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PublishError(f"{path}: not readable JSON ({e})") from None
    if not isinstance(doc, dict):
        raise PublishError(f"{path}: not a study file (a JSON object expected)")
    return doc


def shrink_png(src: Path, dest: Path, max_bytes: int) -> None:
    """Copy a PNG, re-encoded smaller when it is over ``max_bytes``: first as a 256-colour
    palette image (plots use few colours), then at half size until it fits or is 600 px
    wide. Why: dense trajectory plots are 1-2 MB as matplotlib
    writes them, and the repository keeps every published figure."""
    from PIL import Image  # matplotlib's own image dependency; only when publishing

    if src.stat().st_size <= max_bytes:
        shutil.copy2(src, dest)
        return
    try:
        with Image.open(src) as im:
            img = im.convert("RGB")
    except (OSError, ValueError) as e:  # UnidentifiedImageError is an OSError
        raise PublishError(f"{src}: not a readable PNG ({e}); nothing was published") from None
    while True:
        img.quantize(256).save(dest, format="PNG", optimize=True)
        if dest.stat().st_size <= max_bytes or img.width <= 600:
            return
        img = img.resize((img.width // 2, img.height // 2), Image.Resampling.LANCZOS)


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
            if not (last.startswith(README_MARK) and last.endswith(" -->")):
                return None
            m = json.loads(last[len(README_MARK):-4])
    except (OSError, ValueError):
        return None
    ok = (isinstance(m, dict) and m.get("written_by") == "fitting.study.publish" and m.get("kind") in FLAG
          and isinstance(m.get("files"), list))
    return m if ok else None


def _marker(kind: str, files: Sequence[str]) -> dict[str, Any]:
    return {"written_by": "fitting.study.publish", "kind": kind, "files": sorted(files)}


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


def _check_dest(given: str, kind: str, study: Path, replace: bool) -> Path:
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


def _sources(study: Path, state: dict[str, Any]) -> tuple[dict[str, Path], dict[str, Path], list[Any]]:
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


def _models_readme(study: dict[str, Any], entries: list[tuple[str, str, int, str]],
                   files: Sequence[str]) -> str:
    st = study.get("settings", {})
    data = Path(str(st.get("data", "DATA.csv"))).name
    lines = [f"# Models of the `{st.get('profile', '?')}` study on `{data}`", "",
             "Copied from the study's finished tasks by `python -m fitting.study_publish`; the "
             "report made from them is in the matching `docs/results/` folder.", "",
             "| folder | model | seed | from task |", "|---|---|---|---|"]
    lines += [f"| `{d}` | {m} | {s} | `{t}` |" for d, m, s, t in entries]
    variants = [d for d, m, _, _ in entries if m != "BC"]
    first_v = "VMC" if "VMC" in variants else next(iter(variants), None)
    lines += ["", "Each variant folder is a `training.sac.run` run (SB3 policies without replay "
              "buffers, `config.json` with the whole simulation config) plus the all-pairs fit's "
              "`result.json` (its best population) and `fit.json` (every BO evaluation). Load one:", "",
              "```", f"python -m fitting.evaluate --data {data} --model human=replay \\"]
    if first_v:
        lines += [f"    --model {first_v}={{this folder}}/{first_v} "
                  f"--fit {first_v}={{this folder}}/{first_v}/result.json \\"]
    lines += ["    --model BC={this folder}/BC --out OUT", "```", "",
              f"Settings of the study (from study.json): seeds {st.get('seeds')}, folds {st.get('folds')}, "
              f"BO {st.get('iters')} evaluations ({st.get('initial')} random), {st.get('repeats')} rollouts "
              f"per segment, training {json.dumps(st.get('train'))}.", "",
              "The line below marks this folder as written by `fitting.study.publish` (what `--replace` "
              "may replace).", "", README_MARK + json.dumps(_marker("models", files)) + " -->", ""]
    return "\n".join(lines)


def _write_partial(dest: Path, kind: str, files: dict[str, Path], max_bytes: int, readme: str = "") -> Path:
    """``DEST.partial`` written whole, its marker first (so that a crash leaves a folder
    the next publish knows it may remove); a stale one was checked to be publish's own."""
    partial = dest.with_name(dest.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    if kind == "report":
        marker = json.dumps(_marker(kind, [MARKER, *files]), indent=1)
        (partial / MARKER).write_text(marker + "\n", encoding="utf-8")
    else:
        (partial / "README.md").write_text(readme, encoding="utf-8")
    for rel, src in files.items():
        (partial / rel).parent.mkdir(parents=True, exist_ok=True)
        if rel.startswith("figures/"):
            shrink_png(src, partial / rel, max_bytes)
        else:
            shutil.copy2(src, partial / rel)
    return partial


def _swap_into_place(partial: Path, dest: Path) -> None:
    """``partial`` becomes ``dest``; an old ``dest`` is renamed aside, then removed (an old
    ``DEST.old`` was checked to be publish's own)."""
    old = dest.with_name(dest.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if dest.exists():
        os.replace(dest, old)
    os.replace(partial, dest)
    shutil.rmtree(old, ignore_errors=True)


def publish(study: Path, report: str | Path | None, models: str | Path | None, replace: bool = False,
            max_png_kb: int = 400) -> dict[str, Any]:
    """Copy ``study``'s report into ``report`` and its all-pairs models into ``models``,
    everything checked first."""
    state = _read_json(study / "study.json")
    _read_json(study / "results.json")
    rep_files, mod_files, entries = _sources(study, state)
    if report is not None and models is not None:
        r, m = Path(os.path.abspath(report)).resolve(), Path(os.path.abspath(models)).resolve()
        if r == m or r in m.parents or m in r.parents:
            raise PublishError(f"--report {report} and --models {models}: the same folder, or one inside the "
                               "other; give each its own folder; nothing was written")
    dests = {k: _check_dest(str(g), k, study, replace) for k, g in (("report", report), ("models", models))
             if g is not None}
    plan = {"report": (rep_files, ""),
            "models": (mod_files, _models_readme(state, entries, ["README.md", *mod_files]))}
    partials: list[Path] = []
    try:
        for k, dest in dests.items():
            partials.append(_write_partial(dest, k, plan[k][0], max_png_kb * 1024, plan[k][1]))
        for dest in dests.values():
            _swap_into_place(partials.pop(0), dest)
    except BaseException:
        for p in partials:  # written by this run: removed, the destinations left as they were
            shutil.rmtree(p, ignore_errors=True)
        raise
    written: dict[str, Any] = {}
    if "report" in dests:
        written["report"] = {"files": list(REPORT_FILES), "figures": [Path(f).name for f in rep_files
                                                                      if f.startswith("figures/")]}
    if "models" in dests:
        written["models"] = [e[0] for e in entries]
    return written


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fitting.study_publish", description=__doc__.split("\n")[0])
    ap.add_argument("study", help="a finished fitting.study.run --out folder")
    ap.add_argument("--report", help="folder for REPORT.md, results.json, study.json, figures/")
    ap.add_argument("--models", help="folder for the all-pairs models (runs, fits, BC)")
    ap.add_argument("--replace", action="store_true",
                    help="replace destinations an earlier study_publish wrote (never any other folder)")
    ap.add_argument("--max-png-kb", type=int, default=400,
                    help="figures larger than this are re-encoded (256 colours, then half size)")
    a = ap.parse_args(argv)
    if not a.report and not a.models:
        print("error: give --report and/or --models", file=sys.stderr)
        return 2
    if a.max_png_kb < 1:
        print(f"error: --max-png-kb must be a positive number of kB, got {a.max_png_kb}", file=sys.stderr)
        return 2
    try:
        w = publish(Path(a.study), a.report or None, a.models or None, a.replace, a.max_png_kb)
    except PublishError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}; the destinations were left as they were", file=sys.stderr)
        return 2
    for k, v in w.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
