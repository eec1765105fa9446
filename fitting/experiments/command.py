"""``python -m fitting.experiments gap-acceptance|encounter MODEL [MODEL ...] --out DIR``.

The classic crossing experiments (issue 28) on trained runs, BC folders and fitted
populations: ``DIR/<experiment>.json`` (one table per model, ``fitting.experiments.run``)
and ``DIR/<experiment>.png`` (curves per speed and model), both written atomically.

A MODEL is ``PATH`` or ``LABEL=PATH`` (label: the folder's name). A SAC run is simulated in
its own saved simulation (extent, right of way, site); a BC folder, which carries none, in
``--extent`` (default ``leeds``) and ``--right-of-way``. ``--fit [LABEL=]result.json`` gives a
model its fitted population; without one every episode draws its population from the
paper's ranges, as in training.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fitting.experiments.figure import FIGURES
from fitting.experiments.grid import (
    ENCOUNTER_SPEED_KMH,
    EPISODES,
    GAP_SPEEDS_MPH,
    KMH,
    MPH,
    ExperimentError,
    PedestrianStart,
    grid,
    split_inside,
)
from fitting.experiments.run import EXPERIMENTS, TABLE_FORMAT, TABLE_VERSION
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.sim.config import RIGHTS_OF_WAY
from pedmujoco.tools.atomic import atomic_write_json
from pedmujoco.tools.destinations import check_writable
from training.bc.folder import is_bc_dir
from training.loader import load_policy
from training.runfolder.run_dir import refuse_run_folder
from training.runfolder.site import parse_extent


def _grid(text: str, what: str) -> list[float]:
    """'1:7:0.5' (start:stop:step, stop included) or '3,4,5'."""
    try:
        if ":" in text:
            a, b, step = (float(v) for v in text.split(":"))
            if step <= 0 or b < a:
                raise ValueError
            return [float(v) for v in np.round(np.arange(a, b + step / 2, step), 9)]
        values = [float(v) for v in text.split(",") if v.strip()]
        if not values:
            raise ValueError
        return values
    except ValueError:
        raise ExperimentError(f"{what} {text!r}: expected start:stop:step or a,b,c (numbers)") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fitting.experiments", description=__doc__.split("\n\n")[1])
    p.add_argument("experiment", choices=sorted(EXPERIMENTS))
    p.add_argument("models", nargs="+", metavar="MODEL", help="RUN_DIR, BC_DIR or LABEL=PATH")
    p.add_argument("--out", required=True, help="folder for <experiment>.json and .png (not a run folder)")
    p.add_argument("--fit", action="append", default=[], metavar="[LABEL=]RESULT_JSON",
                   help="a fit's result.json: the model's population (one model: no label needed)")
    p.add_argument("--episodes", type=int, default=EPISODES, help=f"episodes per cell (default {EPISODES})")
    p.add_argument("--seed", type=int, default=0, help="seed of every episode's draws and of the "
                   "policies' action sampling (default 0)")
    p.add_argument("--behind-kerb", type=float, default=PedestrianStart.behind_kerb,
                   help="m the pedestrian starts behind the near kerb (default 0.3)")
    p.add_argument("--walking", action="store_true", help="the pedestrian starts walking at 1.3 m/s "
                   "(default: standing)")
    p.add_argument("--speeds-mph", default=",".join(f"{v:g}" for v in GAP_SPEEDS_MPH),
                   help="gap-acceptance: vehicle speeds (mph; default 25,30,35)")
    p.add_argument("--gaps", default="1:7:0.5", help="gap-acceptance: gaps (s; default 1:7:0.5)")
    p.add_argument("--speed-kmh", type=float, default=ENCOUNTER_SPEED_KMH,
                   help="encounter: the vehicle's start speed (km/h; default 50)")
    p.add_argument("--tta", default="2:8:0.5", help="encounter: times to arrival (s; default 2:8:0.5)")
    p.add_argument("--extent", default="leeds", help="BC only: the scenario extent it is simulated "
                   "in (a preset name, JSON or a file, as training's --extent; default leeds)")
    p.add_argument("--right-of-way", choices=RIGHTS_OF_WAY, default="zebra",
                   help="BC only: the crossing's right of way (default zebra)")
    return p


def _labelled(items: Sequence[str]) -> list[tuple[str, str]]:
    out = []
    for it in items:
        label, sep, path = it.partition("=")
        out.append((label, path) if sep else (Path(it).name or it, it))
    return out


def load_model(path: str, ns: argparse.Namespace) -> tuple[JointPolicy, SimConfig]:
    """The policy and the simulation it is run in (module doc)."""
    if is_bc_dir(path):
        extent = parse_extent(ns.extent)
        if extent is None:
            raise ExperimentError("--extent '': BC needs an extent to be simulated in")
        cfg = dataclasses.replace(SimConfig(), extent=extent, max_time=extent.time_limit,
                                  right_of_way=ns.right_of_way)
        return load_policy(path, config=cfg), cfg
    policy = load_policy(path)
    saved = getattr(policy, "sim_config", None)  # a SAC run's own simulation
    if not isinstance(saved, SimConfig):
        raise ExperimentError(f"{path}: neither a SAC run nor a BC folder")
    return policy, saved


def run(ns: argparse.Namespace) -> dict[str, Any]:
    """Every check first (models, fits, grids, --out), then the experiment on each model."""
    models = _labelled(ns.models)
    if len({label for label, _ in models}) != len(models):
        raise ExperimentError("two models have the same label; name them LABEL=PATH")
    fits = _labelled(ns.fit)
    if len(ns.fit) == 1 and "=" not in ns.fit[0] and len(models) == 1:
        fits = [(models[0][0], ns.fit[0])]
    unknown = {label for label, _ in fits} - {label for label, _ in models}
    if unknown:
        raise ExperimentError(f"--fit for no model: {sorted(unknown)}; give LABEL=PATH with a model's label")
    pops: dict[str, Population] = {label: Population.from_fit_result(p) for label, p in fits}
    if ns.episodes <= 0:
        raise ExperimentError(f"--episodes {ns.episodes}: must be > 0")
    if not ns.behind_kerb >= 0:
        raise ExperimentError(f"--behind-kerb {ns.behind_kerb}: must be >= 0 m")
    out = Path(ns.out)
    refuse_run_folder(out, "--out")
    check_writable(out / "x.json", "--out")
    ped = PedestrianStart(ns.behind_kerb, ns.walking)
    if ns.experiment == "gap-acceptance":
        kw: dict[str, Any] = {"speeds_mph": _grid(ns.speeds_mph, "--speeds-mph"),
                              "gaps_s": _grid(ns.gaps, "--gaps")}
    else:
        kw = {"speed_kmh": ns.speed_kmh, "ttas_s": _grid(ns.tta, "--tta")}
    loaded = {label: load_model(path, ns) for label, path in models}
    if ns.experiment == "gap-acceptance":
        cells = grid([v * MPH for v in kw["speeds_mph"]], kw["gaps_s"])
    else:
        cells = grid([ns.speed_kmh * KMH], kw["ttas_s"])
    for label, (_, cfg) in loaded.items():  # a model none of whose cells it can run: before any work
        try:
            split_inside(cells, ped, cfg)
        except ExperimentError as e:
            raise ExperimentError(f"{label}: {e}") from None
    tables = {}
    for label, (policy, cfg) in loaded.items():
        tables[label] = EXPERIMENTS[ns.experiment](policy, cfg, ped=ped, episodes=ns.episodes, seed=ns.seed,
                                                   population=pops.get(label), **kw)
        for r in tables[label]["refused"]:
            print(f"refused: {label}: {r['why']}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    stem = ns.experiment.replace("-", "_")
    doc = {"format": TABLE_FORMAT, "format_version": TABLE_VERSION, "experiment": ns.experiment,
           "models": {label: {"path": path, **tables[label]} for label, path in models}}
    atomic_write_json(out / f"{stem}.json", doc)
    FIGURES[ns.experiment](tables, out / f"{stem}.png")
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        doc = run(ns)
    except (ValueError, OSError) as e:  # ExperimentError, RunError, DestinationError are ValueErrors
        print(f"error: {e}", file=sys.stderr)
        return 2
    stem = ns.experiment.replace("-", "_")
    for label, t in doc["models"].items():
        print(f"{label} ({t['variant']}, {t['right_of_way']}, extent {t['extent']}): "
              f"{len(t['rows'])} cells x {t['episodes_per_cell']} episodes, {len(t['refused'])} refused")
    print(f"wrote {Path(ns.out) / (stem + '.json')} and {stem}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
