"""The run folder of ``python -m training.sac``: format tag, layout, config.json read and write.

Why one module: the trainer writes a run and the loader (:mod:`training.loader`), the
evaluator and the views read it; both sides must agree on one format, and a run made
by older code must either load or be refused with its format version named.

Layout: ``config.json`` (settings, seed, variant, the whole ``SimConfig``, action boxes,
package versions), ``pedestrian.zip`` / ``vehicle.zip`` (SB3), ``progress.csv``,
``eval.csv``, ``reward_curve.png``, ``checkpoint/`` (see :mod:`training.runfolder.checkpoint`).

Format versions: 1 saved only ``dt``, ``max_time`` and the geometry of the simulation
(the rest came from the defaults at load time, and still does for such runs); 2 saves
the whole ``SimConfig``.
"""

from __future__ import annotations

import json
import platform
import subprocess
import time
from importlib import metadata
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import get_variant
from training.settings.config import TrainConfig

RUN_FORMAT = "pedmujoco-sac-run"
RUN_FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
AGENTS = (PED, VEH)
CHECKPOINT = "checkpoint"
CONFIG_JSON = "config.json"


class RunError(ValueError):
    """Bad input to a training run (settings, --out, --resume, --data) or an unreadable run."""


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("numpy", "torch", "stable_baselines3", "mujoco", "gymnasium", "pettingzoo", "scipy",
                "filterpy", "pedmujoco"):
        try:
            out[pkg] = metadata.version(pkg.replace("_", "-"))
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    try:
        root = Path(__file__).resolve().parents[2]
        out["git_commit"] = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                                           capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = "unknown"
    return out


def default_out(cfg: TrainConfig) -> Path:
    return Path("runs") / f"{cfg.variant}-{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_new_out(out: Path) -> None:
    """``--out`` must be new or empty: nothing of another run is ever overwritten."""
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} exists and is not a folder; nothing was overwritten")
    if out.is_dir() and any(out.iterdir()):
        what = "files"
        cj = out / CONFIG_JSON
        if cj.exists():
            try:
                c = json.loads(cj.read_text())
                what = f"a run (variant {c.get('variant')}, seed {c.get('settings', {}).get('seed')})"
            except (OSError, json.JSONDecodeError):
                what = "a run (unreadable config.json)"
        raise RunError(f"--out {out} already holds {what}; nothing was overwritten. Use "
                       f"--resume {out} to continue that run, or choose a new --out")


def refuse_run_folder(path: str | Path, what: str) -> None:
    """A SAC run folder belongs to ``training.sac.run``: no other command writes into it (their
    files would sit beside, or replace, the run's and break its --resume)."""
    cj = Path(path) / CONFIG_JSON
    try:
        fmt = json.loads(cj.read_text()).get("format") if cj.is_file() else None
    except (OSError, ValueError, AttributeError):
        return
    if fmt == RUN_FORMAT:
        raise RunError(f"{what} {path}: is a SAC training run folder (python -m training.sac); "
                       "nothing was written. Choose another folder")


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """config.json of a run folder, checked for its format tag, version and required keys."""
    cj = Path(run_dir) / CONFIG_JSON
    if not cj.is_file():
        raise RunError(f"{run_dir}: not a run folder (no config.json)")
    try:
        d = json.loads(cj.read_text())
    except json.JSONDecodeError as e:
        raise RunError(f"{cj}: bad JSON at line {e.lineno}: {e.msg}") from e
    if d.get("format") != RUN_FORMAT:
        raise RunError(f"{cj}: format {d.get('format')!r}, expected {RUN_FORMAT!r}")
    version = d.get("format_version", 1)
    if version not in READABLE_VERSIONS:
        raise RunError(f"{cj}: run format version {version!r}; this code reads versions "
                       f"{', '.join(map(str, READABLE_VERSIONS))} (a run from newer code?)")
    for key in ("variant", "settings", "sim"):
        if key not in d:
            raise RunError(f"{cj}: missing key {key!r}")
    return d


def run_config_dict(cfg: TrainConfig, sim_cfg: SimConfig, data_info: dict[str, Any],
                    spaces: dict[str, tuple[gym.spaces.Box, gym.spaces.Box]]) -> dict[str, Any]:
    """The config.json of a new run."""
    return {
        "format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION,
        "variant": cfg.variant, "seed": cfg.seed, "settings": cfg.to_dict(),
        "sim": sim_cfg.to_dict(),
        "data": data_info or None,
        "observations": {a: int(spaces[a][0].shape[0]) for a in AGENTS},
        "actions": {a: {"low": spaces[a][1].low.tolist(), "high": spaces[a][1].high.tolist()}
                    for a in AGENTS},
        "tensorboard": find_spec("tensorboard") is not None,
        "versions": package_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def sim_config_from_run(d: dict[str, Any], where: str) -> SimConfig:
    """The run's SimConfig (version 1 runs: their dt, max_time and geometry, defaults for the
    rest), with the saved action boxes checked against the ones it implies."""
    try:
        sim_cfg = SimConfig.from_dict(d["sim"], where=f"{where}: sim")
    except ValueError as e:
        raise RunError(str(e)) from e
    check_action_boxes(d, sim_cfg, where)
    return sim_cfg


def check_action_boxes(d: dict[str, Any], sim_cfg: SimConfig, where: str) -> None:
    """The action ranges saved with the run must be the ones its simulation gives: SB3 maps
    [-1, 1] onto them, so a policy loaded against other ranges would act differently."""
    saved = d.get("actions")
    if not saved:
        return
    boxes = action_spaces(get_variant(d["variant"]), sim_cfg)
    for agent in AGENTS:
        s = saved.get(agent, {})
        low, high = np.asarray(s.get("low", []), float), np.asarray(s.get("high", []), float)
        box = boxes[agent]
        if (low.shape != box.low.shape or high.shape != box.high.shape
                or not np.allclose(low, box.low, rtol=0, atol=1e-6)
                or not np.allclose(high, box.high, rtol=0, atol=1e-6)):
            raise RunError(f"{where}: saved {agent} action box [{low.tolist()}, {high.tolist()}] "
                           f"differs from the simulation's [{box.low.tolist()}, {box.high.tolist()}] "
                           f"(run format version {d.get('format_version', 1)}; trained under other "
                           "action ranges)")
