"""``python -m training.export RUN_DIR --out DIR``: each agent's deterministic actor, usable with torch alone.

Why: AV-testing users want the trained pedestrian (or driver) inside their own
simulator, with nothing but torch. For each agent the folder holds

- ``<agent>.pt``: TorchScript (``torch.jit.load``; also loads in C++ libtorch).
  ``forward(obs)`` maps (N, k) normalised observations in [0, 1] to (N, a) physical
  actions, exactly SB3's ``act(deterministic=True)`` (tanh of the Gaussian mean,
  rescaled to the action Box); ``forward_features(raw)`` takes the (N, k) physical
  features instead and normalises them as the env does (scale, clip to [0, 1]).
- ``<agent>.pt2``: the same ``forward`` as a ``torch.export`` program
  (``torch.export.load(path).module()``), because torch 2.13 deprecates TorchScript.
- ``<agent>.json``: the sidecar: the observation feature table (order, names, units,
  normalisation low/high, what each feature is, a default for parameter features),
  the action names, units and bounds, the variant and its flags, the population,
  dt, the site geometry and the source run.

No ONNX: it would add the ``onnx`` and ``onnxscript`` packages for a three-layer MLP
that TorchScript and ``torch.export`` already carry (docs/ecosystem.md).
``--out`` must be new or empty; the folder is written under a temporary name and
renamed, so it appears complete or not at all.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import os
import shutil
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.humans.params import ALL_PARAM_NAMES, PARAM_RANGES, Population
from pedmujoco.task.observations import Feature
from pedmujoco.task.scoring import scoring_population
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.tools.atomic import current_umask
from pedmujoco.tools.destinations import DestinationError, check_out_folder
from training.loader import SACJointPolicy, load_run
from training.runfolder.run_dir import RunError

EXPORT_FORMAT = "pedmujoco-exported-actor"
EXPORT_FORMAT_VERSION = 1
AGENTS = (PED, VEH)

ACTIONS: dict[str, list[tuple[str, str, str]]] = {
    PED: [("speed", "m/s", "walking speed command"),
          ("heading_change", "rad", "turn this decision, from +y towards +x positive"),
          ("gaze", "rad", "gaze direction relative to the body (variants with acuity only)")],
    VEH: [("target_accel", "m/s^2", "target acceleration along the direction of travel")],
}
"""Action components of each agent, in order: (name, unit, meaning)."""

FRAME = ("crossing frame: origin at the centre of the zebra, x along the road (the vehicle drives "
         "along y = 0 from +x towards -x), y across it (the pedestrian crosses towards +y); headings "
         "from +y, positive towards +x (docs/environment.md)")


class ExportError(ValueError):
    """Bad input to the exporter (run folder, --out, --population)."""


# ---------------------------------------------------------------------------- the module
class PhysicalActor(nn.Module):
    """SB3 SAC's deterministic actor with the action rescaling folded in.

    forward(obs): (N, k) float32 normalised observations -> (N, a) physical actions,
    ``low + (tanh(mu(latent_pi(obs))) + 1) / 2 * (high - low)`` (SB3's ``unscale_action``).
    """

    if TYPE_CHECKING:  # buffers, declared for mypy only (TorchScript infers them)
        act_low: torch.Tensor  # action bounds, physical units
        act_high: torch.Tensor
        obs_low: torch.Tensor  # feature table low, physical units
        obs_span: torch.Tensor  # high - low

    def __init__(self, latent_pi: nn.Module, mu: nn.Module, act_low: torch.Tensor,
                 act_high: torch.Tensor, obs_low: torch.Tensor, obs_high: torch.Tensor) -> None:
        super().__init__()
        self.latent_pi = latent_pi
        self.mu = mu
        self.register_buffer("act_low", act_low)
        self.register_buffer("act_high", act_high)
        self.register_buffer("obs_low", obs_low)
        self.register_buffer("obs_span", obs_high - obs_low)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        scaled = torch.tanh(self.mu(self.latent_pi(obs)))
        return self.act_low + 0.5 * (scaled + 1.0) * (self.act_high - self.act_low)

    @torch.jit.export
    def forward_features(self, raw: torch.Tensor) -> torch.Tensor:
        """(N, k) physical features (units of the sidecar's table) -> (N, a) physical actions."""
        obs = torch.clamp((raw - self.obs_low) / self.obs_span, 0.0, 1.0)
        return self.forward(obs)


def physical_actor(model: SAC, features: list[Feature]) -> PhysicalActor:
    """A standalone copy of ``model``'s deterministic actor (the model is left untouched)."""
    actor = model.actor
    if getattr(actor, "use_sde", False):
        raise ExportError("the actor uses gSDE exploration; only the standard squashed Gaussian "
                          "actor is exported")
    if not isinstance(actor.features_extractor, FlattenExtractor):
        raise ExportError(f"unexpected features extractor {type(actor.features_extractor).__name__}; "
                          "only SB3's FlattenExtractor (flat Box observations) is exported")
    space = model.action_space
    low = torch.as_tensor(space.low, dtype=torch.float32)  # type: ignore[attr-defined]
    high = torch.as_tensor(space.high, dtype=torch.float32)  # type: ignore[attr-defined]
    obs_low = torch.tensor([f.low for f in features], dtype=torch.float32)
    obs_high = torch.tensor([f.high for f in features], dtype=torch.float32)
    module = PhysicalActor(copy.deepcopy(actor.latent_pi), copy.deepcopy(actor.mu), low, high,
                           obs_low, obs_high)
    return module.eval().requires_grad_(False)


# ---------------------------------------------------------------------------- the sidecar
def feature_kind(name: str) -> str:
    """What an observation feature is, for a user who must fill it in."""
    if name in ALL_PARAM_NAMES:
        return "parameter"  # this agent's own non-policy parameter, constant over an episode
    if name.startswith(("mu_", "sigma_")):
        return "population"  # the other agent's population (mu, sigma), constant
    if name.startswith("ctx"):
        return "context"  # a listed context pedestrian (runs with context): 0 where the slot is empty
    if name.endswith(("_est", "_var")):
        return "belief"  # perceived state of the other agent (mean or variance)
    if name == "t":
        return "time"
    return "own_state"


def feature_default(name: str, population: Population) -> float | None:
    """The value a parameter or population feature takes for ``population`` (None for states)."""
    kind = feature_kind(name)
    if kind == "parameter":
        return float(population.mu[name])  # the population's mean individual
    if kind == "population":
        stat, param = name.split("_", 1)
        return float((population.mu if stat == "mu" else population.sigma)[param])
    return None


def sidecar(agent: str, variant: Variant, policy: SACJointPolicy, population: Population,
            population_source: str, files: dict[str, str], zip_sha256: str) -> dict[str, Any]:
    feats = policy.features(agent)  # the run's observation ranges (the driver's context slots too)
    space = action_spaces(variant, policy.sim_config)[agent]
    actions = ACTIONS[agent][: int(space.shape[0])]
    cfg = policy.config
    return {
        "format": EXPORT_FORMAT, "format_version": EXPORT_FORMAT_VERSION,
        "agent": agent,
        "variant": variant.name,
        "variant_flags": dataclasses.asdict(variant),
        "files": files,
        "input": {"shape": ["N", len(feats)], "dtype": "float32",
                  "normalisation": "obs[:, i] = clip((raw[:, i] - low_i) / (high_i - low_i), 0, 1); "
                                   "forward_features(raw) does this itself"},
        "observation": [
            {"index": i, "name": f.name, "unit": f.unit, "low": f.low, "high": f.high,
             "kind": feature_kind(f.name), "default": feature_default(f.name, population)}
            for i, f in enumerate(feats)],
        "action": [
            {"index": i, "name": n, "unit": u, "meaning": m, "low": float(space.low[i]),
             "high": float(space.high[i])}
            for i, (n, u, m) in enumerate(actions)],
        "deterministic": "tanh of the Gaussian mean rescaled to the action bounds: SB3's "
                         "predict(deterministic=True), training.loader's act(deterministic=True)",
        "dt_s": policy.dt,
        "frame": FRAME,
        "site_geometry": policy.sim_config.geometry.to_dict(),
        "population": {"source": population_source, "mu": dict(population.mu),
                       "sigma": dict(population.sigma)},
        "training_population_ranges": {
            p: {"mu": list(r[0]), "sigma": list(r[1])} for p, r in PARAM_RANGES.items()},
        "source_run": {"path": str(policy.run_dir.resolve()), "seed": cfg.get("seed"),
                       "created": cfg.get("created"), f"{agent}.zip sha256": zip_sha256,
                       "git_commit": cfg.get("versions", {}).get("git_commit")},
        "versions": {"torch": torch.__version__, "stable_baselines3": _version("stable-baselines3"),
                     "pedmujoco": _version("pedmujoco")},
    }


def _version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "not installed"


def read_population(path: Path) -> Population:
    """A fit result (``{"best": {"mu_nu_ped": .., ...}}``, as ``python -m fitting.fit`` writes)."""
    try:
        return Population.from_fit_result(path)
    except ValueError as e:
        raise ExportError(f"--population {e}") from e


# ---------------------------------------------------------------------------- writing
def check_new_or_empty(out: Path) -> None:
    """``--out`` new or empty, not the working folder (``--out .`` once ended in an OSError from
    removing it) and writable, before any work: the checks every command makes."""
    try:
        check_out_folder(out, "--out")
    except DestinationError as e:
        raise ExportError(str(e)) from None


def export_run(run_dir: str | Path, out: str | Path, population: Population | None = None,
               population_source: str | None = None) -> Path:
    """Export both actors of a training run into the new or empty folder ``out``."""
    out = Path(out)
    check_new_or_empty(out)
    try:
        policy = load_run(run_dir)
    except RunError as e:
        raise ExportError(str(e)) from e
    except (ValueError, OSError, zipfile.BadZipFile) as e:  # SB3 on a truncated or corrupt zip
        raise ExportError(f"{run_dir}: its policies cannot be loaded ({type(e).__name__}: {e}); "
                          "nothing was written") from e
    if population is None:
        population, source = scoring_population(get_variant(policy.variant))
    else:
        source = population_source or "given"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".tmp_{out.name}_"))
    try:
        tmp.chmod(0o777 & ~current_umask())  # mkdtemp's 0700, as a mkdir would have made it
        for agent in AGENTS:
            _write_agent(tmp, agent, policy, population, source)
        if out.exists():
            out.rmdir()  # empty (checked above); os.replace needs the name free on every OS
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return out


def _write_agent(folder: Path, agent: str, policy: SACJointPolicy, population: Population,
                 source: str) -> None:
    v = policy.variant
    feats = policy.features(agent)  # the run's observation ranges (the driver's context slots too)
    module = physical_actor(policy.models[agent], feats)
    files = {"torchscript": f"{agent}.pt", "torch_export": f"{agent}.pt2", "sidecar": f"{agent}.json"}
    with warnings.catch_warnings():  # torch 2.13 deprecates TorchScript; we write both formats
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(torch.jit.script(module), str(folder / files["torchscript"]))
    example = (torch.full((2, len(feats)), 0.5),)
    n = torch.export.Dim("n", min=1)
    program = torch.export.export(module, example, dynamic_shapes=({0: n},))
    torch.export.save(program, str(folder / files["torch_export"]))
    digest = hashlib.sha256((policy.run_dir / f"{agent}.zip").read_bytes()).hexdigest()
    doc = sidecar(agent, v, policy, population, source, files, digest)
    (folder / files["sidecar"]).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.export", description=__doc__.split("\n")[0])
    p.add_argument("run_dir", type=Path, help="training run folder (python -m training.sac)")
    p.add_argument("--out", type=Path, required=True, help="new or empty folder to write")
    p.add_argument("--population", type=Path, default=None,
                   help="fit result JSON ({'best': {...}}) whose population goes into the sidecar "
                        "(default: the midpoint of the paper's ranges)")
    a = p.parse_args(argv)
    try:
        pop = read_population(a.population) if a.population is not None else None
        out = export_run(a.run_dir, a.out, pop, f"fit result {a.population}" if pop else None)
    except ExportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the place turned out not writable, disk full: no traceback
        print(f"error: --out {a.out}: cannot write the export ({e.strerror or e}"
              f"{': ' + str(e.filename) if e.filename else ''}); nothing was written", file=sys.stderr)
        return 2
    print(f"wrote {', '.join(sorted(f.name for f in out.iterdir()))} to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
