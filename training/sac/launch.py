"""A SAC run's entry points as a library: a new run (:func:`start_run`), a resumed one
(:func:`resume_run`), a run trained to the end (:func:`train`).

Why apart from the command (``training/sac/run.py``, ``python -m training.sac``): the study
(``fitting/study/tasks.py``), the demo, the benchmarks and the tests start and resume runs
by these functions; the command only parses its options, calls them and prints. The loop
is :class:`training.sac.trainer.Trainer`, the run folder's format
:mod:`training.runfolder.run_dir`, the checkpoint :mod:`training.runfolder.checkpoint`.

The run folder holds ``config.json`` (every setting, the seed, the variant, the whole
simulation config, package versions), ``pedestrian.zip`` / ``vehicle.zip`` (SB3 format),
``progress.csv``, ``eval.csv``, ``reward_curve.png`` and ``checkpoint/`` (models,
replay buffers and the exact loop state, written atomically), so a resumed run
continues as if it had not stopped.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from pedmujoco.tools.atomic import atomic_write_text
from pedmujoco.tools.destinations import check_writable
from training.runfolder.agents import agent_spaces
from training.runfolder.checkpoint import has_checkpoint, remove_stale_temps
from training.runfolder.run_dir import (
    CONFIG_JSON,
    RunError,
    check_new_out,
    default_out,
    read_run_config,
    run_config_dict,
    sim_config_from_run,
)
from training.runfolder.site import training_site
from training.sac.trainer import Trainer
from training.settings.config import RESUMABLE, TrainConfig

__all__ = ["RunError", "Trainer", "check_same_data", "resume_run", "start_run", "train"]


def start_run(cfg: TrainConfig, out: Path | None = None, progress: bool = False) -> Trainer:
    """A new run in ``out`` (new or empty folder): writes config.json, returns the trainer."""
    out = Path(out) if out is not None else default_out(cfg)
    check_new_out(out)
    check_writable(out, "--out")
    site = training_site(cfg)
    out.mkdir(parents=True, exist_ok=True)
    # config.json first: a run killed at any later moment is a run folder --resume continues.
    spaces = agent_spaces(cfg, site.sim_cfg)
    atomic_write_text(out / CONFIG_JSON,
                      json.dumps(run_config_dict(cfg, site.sim_cfg, site.data_info, spaces), indent=2)
                      + "\n")
    return Trainer(cfg, out, site, resume=False, progress=progress)


def resume_run(run_dir: Path, overrides: dict[str, Any] | None = None,
               progress: bool = False) -> Trainer:
    """Continue ``run_dir``; only the settings in RESUMABLE may be changed."""
    run_dir = Path(run_dir)
    d = read_run_config(run_dir)
    saved = TrainConfig.from_dict(d["settings"], where=str(run_dir / CONFIG_JSON))
    merged = saved.to_dict()
    for k, v in (overrides or {}).items():
        old = merged[k] if k != "net_arch" else tuple(merged[k])
        if v != old:
            if k not in RESUMABLE:
                raise RunError(f"--resume {run_dir}: setting {k} is {old!r} in the run, "
                               f"{v!r} given; only {', '.join(RESUMABLE)} may change")
            merged[k] = v
    cfg = TrainConfig.from_dict(merged)
    # The run carries its whole simulation: a resumed run trains in the saved one (its start
    # states in its saved extent), whatever the defaults have become since.
    saved_sim = sim_config_from_run(d, str(run_dir / CONFIG_JSON))
    site = training_site(cfg, resumed=saved_sim.extent)
    site.sim_cfg = saved_sim
    check_same_data(run_dir, d, site.data_info, cfg.data)
    for p in remove_stale_temps(run_dir):
        print(f"note: removed {p}, a checkpoint left half-written by a kill", file=sys.stderr)
    resume = has_checkpoint(run_dir)
    if not resume:
        print(f"note: --resume {run_dir}: no checkpoint yet (stopped before the first one); "
              "restarting the run from step 0 with its saved settings", file=sys.stderr)
    tr = Trainer(cfg, run_dir, site, resume=resume, progress=progress)
    if cfg != saved:
        d["settings"] = cfg.to_dict()
        d.setdefault("resumed", []).append({"time": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                            "from_step": tr.env_steps, "settings": cfg.to_dict()})
        atomic_write_text(run_dir / CONFIG_JSON, json.dumps(d, indent=2) + "\n")
    return tr


def check_same_data(run_dir: Path, d: dict[str, Any], now: dict[str, Any], data: str) -> None:
    """Both files of the run's data set (CSV and meta.json: start states and site) must be the
    ones it started with; runs older than the meta.json hash have only the CSV's checked."""
    old = d.get("data") or {}
    for key, what in (("sha256", "CSV"), ("meta_sha256", "meta.json")):
        if old.get(key) and now.get(key) != old[key]:
            raise RunError(f"--resume {run_dir}: data set {data}: its {what} changed since the run "
                           f"started ({key} differs); resuming would train on other start states "
                           "or another site than config.json records")


def train(cfg: TrainConfig, out: Path | None = None, progress: bool = False) -> Path:
    """Train a new run to the end; returns its folder."""
    tr = start_run(cfg, out, progress)
    tr.run()
    return tr.out
