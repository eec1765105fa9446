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
  task's wall/CPU time), ``figures/*.png`` (re-encoded smaller above ``--max-png-kb``).
- ``MODELS`` folder: per variant ``V`` the run of the study's first seed in ``V/`` and of
  seed ``s`` in ``V-s<s>/`` (``pedestrian.zip`` and ``vehicle.zip``, SB3 policies without
  replay buffers; ``config.json``; ``progress.csv``, ``eval.csv``; the all-pairs fit's
  ``result.json`` and ``fit.json``); BC of all pairs in ``BC/`` and ``BC-s<s>/``; a
  generated ``README.md`` with the commands that load them.

Each destination is written into ``DEST.partial`` and renamed into place; an existing
destination is replaced only with ``--replace`` (it is renamed aside first and removed
after the new one is in place, so a crash leaves the old or the new, never half).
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

from pedmujoco.destinations import DestinationError, check_new_or_empty_dir, check_writable

RUN_FILES = ("pedestrian.zip", "vehicle.zip", "config.json", "progress.csv", "eval.csv")
FIT_FILES = ("result.json", "fit.json")
BC_FILES = ("bc.json", "bc_state.pt", "losses.csv")
REPORT_FILES = ("REPORT.md", "results.json", "study.json")


class PublishError(ValueError):
    """A study folder that cannot be published (names the file) or a bad destination."""


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PublishError(f"{path}: missing (is this a finished study folder?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PublishError(f"{path}: not readable JSON ({e})") from None


def _task_dir(study: Path, task_id: str, state: dict[str, Any]) -> Path:
    st = state.get("tasks", {}).get(task_id, {}).get("status")
    d = study / "tasks" / task_id
    if st not in ("done", "reused") or not d.is_dir():
        raise PublishError(f"{study / 'study.json'}: task {task_id} is {st or 'absent'}, not finished; "
                           "publish a complete study")
    return d


def shrink_png(src: Path, dest: Path, max_bytes: int) -> None:
    """Copy a PNG, re-encoded smaller when it is over ``max_bytes``: first as a 256-colour
    palette image (plots use few colours), then at half size until it fits or is 600 px
    wide. Why: dense trajectory plots are 1-2 MB as matplotlib
    writes them, and the repository keeps every published figure."""
    from PIL import Image  # matplotlib's own image dependency; only when publishing

    if src.stat().st_size <= max_bytes:
        shutil.copy2(src, dest)
        return
    with Image.open(src) as im:
        img = im.convert("RGB")
    while True:
        img.quantize(256).save(dest, format="PNG", optimize=True)
        if dest.stat().st_size <= max_bytes or img.width <= 600:
            return
        img = img.resize((img.width // 2, img.height // 2), Image.Resampling.LANCZOS)


def _copy(src_dir: Path, names: Sequence[str], dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for n in names:
        if not (src_dir / n).is_file():
            raise PublishError(f"{src_dir / n}: missing")
        shutil.copy2(src_dir / n, dest / n)


def _model_name(base: str, seed: int, first: int) -> str:
    return base if seed == first else f"{base}-s{seed}"


def _swap_into_place(partial: Path, dest: Path) -> None:
    """``partial`` becomes ``dest``; an old ``dest`` is renamed aside, then removed."""
    old = dest.with_name(dest.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if dest.exists():
        os.replace(dest, old)
    os.replace(partial, dest)
    shutil.rmtree(old, ignore_errors=True)


def _prepare(dest: Path, replace: bool, flag: str) -> Path:
    """``DEST.partial``, fresh; ``dest`` checked first (pedmujoco.destinations: new or empty
    unless ``replace``, writable)."""
    try:
        check_writable(dest, flag)
        if not (replace and dest.is_dir()):  # with --replace a folder is swapped out whole
            check_new_or_empty_dir(dest, flag)
    except DestinationError as e:
        raise PublishError(f"{e} (--replace replaces a published folder)") from None
    partial = dest.with_name(dest.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    return partial


def _models_readme(name: str, study: dict[str, Any], entries: list[tuple[str, str, int, str]]) -> str:
    st = study.get("settings", {})
    data = Path(str(st.get("data", "DATA.csv"))).name
    lines = [f"# Models of the `{st.get('profile', '?')}` study on `{data}`", "",
             "Copied from the study's finished tasks by `python -m fitting.study_publish`; the "
             "report made from them is in the matching `docs/results/` folder.", "",
             "| folder | model | seed | from task |", "|---|---|---|---|"]
    lines += [f"| `{d}` | {m} | {s} | `{t}` |" for d, m, s, t in entries]
    variants = [d for d, m, _, _ in entries if m != "BC"]
    first_v = "VMC" if "VMC" in variants else next(iter(variants), None)
    lines += ["", "Each variant folder is a `training.sac` run (SB3 policies without replay "
              "buffers, `config.json` with the whole simulation config) plus the all-pairs fit's "
              "`result.json` (its best population) and `fit.json` (every BO evaluation). Load one:", "",
              "```", f"python -m fitting.evaluate --data {data} --model human=replay \\"]
    if first_v:
        lines += [f"    --model {first_v}={{this folder}}/{first_v} "
                  f"--fit {first_v}={{this folder}}/{first_v}/result.json \\"]
    lines += ["    --model BC={this folder}/BC --out OUT", "```", "",
              f"Settings of the study (from study.json): seeds {st.get('seeds')}, folds {st.get('folds')}, "
              f"BO {st.get('iters')} evaluations ({st.get('initial')} random), {st.get('repeats')} rollouts "
              f"per segment, training {json.dumps(st.get('train'))}.", ""]
    return "\n".join(lines)


def publish(study: Path, report: Path | None, models: Path | None, replace: bool = False,
            max_png_kb: int = 400) -> dict[str, Any]:
    """Copy ``study``'s report into ``report`` and its all-pairs models into ``models``."""
    state = _read_json(study / "study.json")
    _read_json(study / "results.json")
    st = state.get("settings") or {}
    variants, seeds = list(st.get("variants", [])), [int(s) for s in st.get("seeds", [])]
    if not seeds:
        raise PublishError(f"{study / 'study.json'}: no settings.seeds")
    written: dict[str, Any] = {}
    if report is not None:
        part = _prepare(report, replace, "--report")
        _copy(study, REPORT_FILES, part)
        figs = sorted((study / "figures").glob("*.png"))
        (part / "figures").mkdir()
        for f in figs:
            shrink_png(f, part / "figures" / f.name, max_png_kb * 1024)
        _swap_into_place(part, report)
        written["report"] = {"files": list(REPORT_FILES), "figures": [f.name for f in figs]}
    if models is not None:
        # every source is checked before anything is copied
        srcs = [(v, s, _task_dir(study, f"train-{v}-s{s}", state), _task_dir(study, f"fit-{v}-s{s}", state))
                for v in variants for s in seeds]
        bcs = [(s, _task_dir(study, f"bc-s{s}", state)) for s in seeds]
        part = _prepare(models, replace, "--models")
        entries = []
        for v, s, run, fit in srcs:
            d = _model_name(v, s, seeds[0])
            _copy(run, RUN_FILES, part / d)
            _copy(fit, FIT_FILES, part / d)
            entries.append((d, v, s, f"train-{v}-s{s}, fit-{v}-s{s}"))
        for s, bc in bcs:
            d = _model_name("BC", s, seeds[0])
            _copy(bc, BC_FILES, part / d)
            entries.append((d, "BC", s, f"bc-s{s}"))
        (part / "README.md").write_text(_models_readme(models.name, state, entries), encoding="utf-8")
        _swap_into_place(part, models)
        written["models"] = [e[0] for e in entries]
    return written


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fitting.study_publish", description=__doc__.split("\n")[0])
    ap.add_argument("study", help="a finished fitting.study --out folder")
    ap.add_argument("--report", help="folder for REPORT.md, results.json, study.json, figures/")
    ap.add_argument("--models", help="folder for the all-pairs models (runs, fits, BC)")
    ap.add_argument("--replace", action="store_true", help="replace non-empty destinations")
    ap.add_argument("--max-png-kb", type=int, default=400,
                    help="figures larger than this are re-encoded (256 colours, then half size)")
    a = ap.parse_args(argv)
    if not a.report and not a.models:
        print("error: give --report and/or --models", file=sys.stderr)
        return 2
    try:
        w = publish(Path(a.study), Path(a.report) if a.report else None,
                    Path(a.models) if a.models else None, a.replace, a.max_png_kb)
    except PublishError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for k, v in w.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
