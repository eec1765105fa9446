"""``load_run(run_dir) -> JointPolicy``: the one loader of trained runs; ``load_policy(spec)`` for any policy.

Evaluation, fitting, rendering and the demo all go through it, so they all see the
same checks: the folder is a training run, its variant is the one asked for, the
saved models' observation sizes match the variant's feature tables. ``act`` is
batched and returns physical actions (the env's Boxes), stochastic or deterministic.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

from pedmujoco.envs.env import PED, VEH
from pedmujoco.envs.policy import ConstantPolicy, JointPolicy, RandomPolicy
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.observations import Feature, context_features, pedestrian_features, vehicle_features
from pedmujoco.task.variants import Variant, get_variant
from training.bc.folder import is_bc_dir, load_bc
from training.runfolder.run_dir import CHECKPOINT, RunError, read_run_config, sim_config_from_run


def _width(space: gym.spaces.Space) -> int:
    """Length of a 1-D Box observation space."""
    shape = space.shape
    if not shape:
        raise ValueError(f"expected a 1-D Box space, got {space}")
    return int(shape[0])

def run_features(agent: str, variant: Variant, sim_cfg: SimConfig) -> list[Feature]:
    """The observation table of ``agent`` in a run simulated in ``sim_cfg``."""
    ext = sim_cfg.extent
    if agent == PED:
        return pedestrian_features(variant, ext)
    return vehicle_features(variant, ext) + context_features(variant, ext, sim_cfg.context_k)


class SACJointPolicy:
    """Both SB3 SAC actors of one run, behind the ``pedmujoco.envs.policy.JointPolicy`` protocol."""

    def __init__(self, ped: SAC, veh: SAC, variant: Variant, sim_config: SimConfig,
                 run_dir: Path, config: dict) -> None:
        self.models = {PED: ped, VEH: veh}
        self.variant = variant
        self.sim_config = sim_config
        self.dt = sim_config.dt  # s
        self.run_dir = run_dir
        self.config = config

    @property
    def geometry(self):  # type: ignore[no-untyped-def]
        """The site the policies were trained on (a data set's, or the default)."""
        return self.sim_config.geometry

    def features(self, agent: str) -> list[Feature]:
        """``agent``'s observation table in this run: at its extent, the driver's with its
        ``context_k`` context slots (what ``BatchSim`` normalises with)."""
        return run_features(agent, self.variant, self.sim_config)

    def _act(self, agent: str, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        m = self.models[agent]
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != _width(m.observation_space):
            raise ValueError(f"{agent} observations must have shape (N, {_width(m.observation_space)}),"
                             f" got {obs.shape}")
        with torch.no_grad():
            scaled = m.actor(torch.as_tensor(obs), deterministic=deterministic).numpy()
        return m.policy.unscale_action(scaled.astype(np.float64))

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray,
            deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(N, k_ped), (N, k_veh) normalised observations -> (N, a_ped), (N, 1) physical actions.

        Stochastic actions draw from torch's generator (seed it with ``torch.manual_seed``)."""
        return self._act(PED, obs_ped, deterministic), self._act(VEH, obs_veh, deterministic)


def load_run(run_dir: str | Path, variant: str | Variant | None = None,
             checkpoint: bool = False) -> SACJointPolicy:
    """Load the policies of a training run folder.

    Args:
        run_dir: folder written by ``python -m training.sac``.
        variant: if given, the run must have been trained for this variant.
        checkpoint: load the last checkpoint instead of the final policies.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: no such run folder")
    d = read_run_config(run_dir)
    run_variant = get_variant(d["variant"])
    if variant is not None:
        want = get_variant(variant)
        if want.name != run_variant.name:
            raise RunError(f"{run_dir}: run was trained for variant {run_variant.name}, "
                           f"not {want.name}")
    sim_cfg = sim_config_from_run(d, str(run_dir / "config.json"))
    folder = run_dir / CHECKPOINT if checkpoint else run_dir
    models = {}
    expected = {a: len(run_features(a, run_variant, sim_cfg)) for a in (PED, VEH)}
    for agent in (PED, VEH):
        path = folder / f"{agent}.zip"
        if not path.is_file():
            raise RunError(f"{run_dir}: missing {path.relative_to(run_dir)} (run not finished "
                           "or not checkpointed yet)")
        m = SAC.load(path, device="cpu")
        k = _width(m.observation_space)
        if k != expected[agent]:
            raise RunError(f"{path}: observation size {k} but variant {run_variant.name} has "
                           f"{expected[agent]} {agent} features (model from another code version?)")
        models[agent] = m
    return SACJointPolicy(models[PED], models[VEH], run_variant, sim_cfg, run_dir, d)


def load_policy(spec: str | Path, variant: str | None = None, config: SimConfig | None = None,
                seed: int = 0) -> JointPolicy:
    """The one loader of a policy by name: ``constant:V`` / ``random:V`` (demo policies, at
    the project's control step), a BC folder (holds ``bc.json``; simulated in ``config``),
    or a SAC run folder (``variant``, if given, must be the run's).

    Raises ValueError (a RunError for runs) naming the spec."""
    text = str(spec)
    kind, _, var = text.partition(":")
    if var and kind in ("constant", "random"):
        v = get_variant(var)
        return ConstantPolicy(v) if kind == "constant" else RandomPolicy(v, seed=seed)
    d = Path(spec)
    if not d.is_dir():
        raise ValueError(f"{d} is not a folder (nor 'constant:V', 'random:V')")
    if is_bc_dir(d):
        return load_bc(d, config=config)
    return load_run(d, variant=variant)
