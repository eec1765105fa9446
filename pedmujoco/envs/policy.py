"""The joint-policy interface every consumer uses (training, evaluation, fitting, BC, rendering).

A joint policy maps both agents' batched, normalised observations to batched,
physical actions (the env's action Boxes). The SAC run loader
(``training.loader.load_run``) and the BC baseline both return one, so the
evaluator, the fitter and the renderer never care which model they run.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from pedmujoco.envs.env import action_spaces
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import Variant, get_variant


@runtime_checkable
class JointPolicy(Protocol):
    variant: Variant
    dt: float  # s, control step the policy was trained at

    def act(
        self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, k_ped), (N, k_veh) observations -> (N, a_ped), (N, 1) physical actions."""
        ...


class RandomPolicy:
    """Uniform actions in the action Boxes, from its own generator (tests, demos)."""

    def __init__(self, variant: str | Variant, seed: int | None = 0,
                 config: SimConfig | None = None) -> None:
        self.variant = get_variant(variant)
        cfg = config or SimConfig()
        self.dt = cfg.dt
        sp = action_spaces(self.variant, cfg)
        self._lo = [sp[a].low.astype(float) for a in ("pedestrian", "vehicle")]
        self._hi = [sp[a].high.astype(float) for a in ("pedestrian", "vehicle")]
        self.rng = np.random.default_rng(seed)

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True):
        n = len(obs_ped)
        bounds = zip(self._lo, self._hi, strict=True)
        return tuple(self.rng.uniform(lo, hi, size=(n, len(lo))) for lo, hi in bounds)


class ConstantPolicy:
    """Fixed physical actions: walk straight at ``ped_speed``, keep ``veh_accel``."""

    def __init__(self, variant: str | Variant, ped_speed: float = 1.3, veh_accel: float = 0.0,
                 gaze: float = 0.0, dt: float = 0.1) -> None:
        self.variant = get_variant(variant)
        self.dt = dt
        self._ped = [ped_speed, 0.0] + ([gaze] if self.variant.acuity else [])
        self._veh = [veh_accel]

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True):
        n = len(obs_ped)
        return np.tile(self._ped, (n, 1)), np.tile(self._veh, (n, 1))
