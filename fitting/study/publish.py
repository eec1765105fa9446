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
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fitting.study.publish_checks import REPORT_FILES, PublishError, check_dest, read_json, sources
from fitting.study.publish_write import models_readme, swap_into_place, write_partial


def publish(study: Path, report: str | Path | None, models: str | Path | None, replace: bool = False,
            max_png_kb: int = 400) -> dict[str, Any]:
    """Copy ``study``'s report into ``report`` and its all-pairs models into ``models``,
    everything checked first."""
    state = read_json(study / "study.json")
    read_json(study / "results.json")
    rep_files, mod_files, entries = sources(study, state)
    if report is not None and models is not None:
        r, m = Path(os.path.abspath(report)).resolve(), Path(os.path.abspath(models)).resolve()
        if r == m or r in m.parents or m in r.parents:
            raise PublishError(f"--report {report} and --models {models}: the same folder, or one inside the "
                               "other; give each its own folder; nothing was written")
    dests = {k: check_dest(str(g), k, study, replace) for k, g in (("report", report), ("models", models))
             if g is not None}
    plan = {"report": (rep_files, ""),
            "models": (mod_files, models_readme(state, entries, ["README.md", *mod_files]))}
    partials: list[Path] = []
    try:
        for k, dest in dests.items():
            partials.append(write_partial(dest, k, plan[k][0], max_png_kb * 1024, plan[k][1]))
        for dest in dests.values():
            swap_into_place(partials.pop(0), dest)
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
