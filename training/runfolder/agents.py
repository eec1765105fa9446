"""One SB3 ``SAC`` per agent, built on that agent's spaces, and saved atomically.

Why a stand-in env: SB3 builds a model from an env's spaces, but the transitions come
from the trainer's joint episodes, so the env is never stepped.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.sim.config import SimConfig
from pedmujoco.task.observations import context_features, pedestrian_features, vehicle_features
from pedmujoco.task.variants import get_variant
from pedmujoco.tools.atomic import atomic_write_bytes
from training.runfolder.hr_loss import BCTargetBuffer, regularise
from training.settings.config import DEVICES, TrainConfig

Spaces = dict[str, tuple[gym.spaces.Box, gym.spaces.Box]]
"""Per agent: (observation Box in [0, 1], physical action Box)."""


class AgentSpaces(gym.Env):
    """A single-agent stand-in holding one agent's spaces, so SB3 can build its SAC.

    It is never stepped: transitions come from the joint episodes of the trainer."""

    def __init__(self, obs_space: gym.spaces.Box, act_space: gym.spaces.Box) -> None:
        self.observation_space = obs_space
        self.action_space = act_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        return np.zeros(self.observation_space.shape or (), np.float32), {}

    def step(self, action):  # type: ignore[no-untyped-def]
        raise RuntimeError("AgentSpaces is a stand-in for SB3; the trainer steps the joint episodes")


def agent_spaces(cfg: TrainConfig, sim_cfg: SimConfig) -> Spaces:
    """Both agents' (observation, action) boxes. The observation width is read from the
    feature tables ``BatchSim`` normalises with (``pedestrian_features``/``vehicle_features``
    of the variant at the run's extent, the driver's with its ``context_k`` context slots), so no
    scene is compiled to count features."""
    v = get_variant(cfg.variant)
    acts = action_spaces(v, sim_cfg)
    n_ped = len(pedestrian_features(v, sim_cfg.extent))
    n_veh = len(vehicle_features(v, sim_cfg.extent) + context_features(v, sim_cfg.extent, sim_cfg.context_k))
    return {
        PED: (gym.spaces.Box(0.0, 1.0, (n_ped,), np.float32), acts[PED]),
        VEH: (gym.spaces.Box(0.0, 1.0, (n_veh,), np.float32), acts[VEH]),
    }


def resolve_device(device: str) -> str:
    """``TrainConfig.device`` -> the torch device SB3 gets: 'auto' is cuda when torch sees a
    CUDA GPU, else cpu; 'cuda' without one is an error (SB3 would fall back silently)."""
    import torch  # already imported by stable_baselines3; named here for torch.cuda

    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    has_cuda = bool(torch.cuda.is_available())
    if device == "cuda" and not has_cuda:
        raise ValueError("--device cuda: torch sees no CUDA GPU on this machine (use cpu or auto)")
    if device == "auto":
        return "cuda" if has_cuda else "cpu"
    return device


def _ent_coef(cfg: TrainConfig) -> str | float:
    return cfg.ent_coef if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)


def _optimizer_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """SB3's ``optimizer_kwargs`` for actor and critics; 'loop' passes none (SB3's default
    Adam, as runs before the setting: bit-identical to them)."""
    if cfg.adam == "loop":
        return {}
    return {"optimizer_kwargs": {cfg.adam: True}}


def _hr_kwargs(cfg: TrainConfig, bc_dims: int) -> dict[str, Any]:
    """With ``hr_lambda`` > 0 the replay buffer that carries the BC targets and the
    regulariser's settings (training.runfolder.hr_loss); with 0 nothing: SB3's own buffer,
    so such a run is the run before issue 32 bit for bit."""
    if cfg.hr_lambda == 0:
        return {}
    if bc_dims <= 0:
        raise ValueError("hr_lambda > 0 needs the number of actions the BC policy gives (bc_dims)")
    return {"replay_buffer_class": BCTargetBuffer,
            "replay_buffer_kwargs": {"hr_lambda": cfg.hr_lambda, "hr_bc_sd": cfg.hr_bc_sd,
                                     "bc_dims": bc_dims}}


def make_model(cfg: TrainConfig, obs_space: gym.spaces.Box, act_space: gym.spaces.Box,
               seed: int, bc_dims: int = 0) -> SAC:
    """The agent's SAC, with an in-memory logger so it can ``train()`` as built (SB3 sets
    one only in ``learn()``, which the trainer never calls; training.sac.tb_log replaces it).
    ``bc_dims``: the leading actions the BC policy gives, regularised when ``hr_lambda`` > 0."""
    model = SAC(
        "MlpPolicy", AgentSpaces(obs_space, act_space),
        learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size, batch_size=cfg.batch_size,
        gamma=cfg.gamma, tau=cfg.tau, ent_coef=_ent_coef(cfg), learning_starts=0,
        policy_kwargs={"net_arch": list(cfg.net_arch), **_optimizer_kwargs(cfg)}, seed=seed,
        device=resolve_device(cfg.device), verbose=0, **_hr_kwargs(cfg, bc_dims),
    )
    model.set_logger(configure(None, []))
    regularise(model)
    return model


def save_model_atomic(model: SAC, path: Path) -> None:
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())
