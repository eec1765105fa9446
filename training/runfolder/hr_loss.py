"""The human-regularised actor loss (issue 32): SAC's actor loss plus lambda * KL(pi || pi_BC).

Why through these two hooks: SB3's ``SAC.train`` computes the actor loss inline, with no
method to override short of copying it. Its own extension points suffice without touching
it:

- ``SAC(replay_buffer_class=..., replay_buffer_kwargs=...)``: :class:`BCTargetBuffer`, a
  ``ReplayBuffer`` that stores, beside each transition, the BC policy's pre-tanh action
  mean on the simulator's true state at the transition's observation (the trainer hands
  it in ``infos``, the per-transition channel of ``ReplayBuffer.add``), and keeps the last
  sampled batch's observations and targets;
- torch's ``Optimizer.register_step_pre_hook`` on the actor's optimiser: just before the
  actor's Adam step, :func:`regularise`'s hook adds ``lambda * grad KL`` to the gradients
  SAC's ``actor_loss.backward()`` left there. The actor's parameters have not changed since
  SAC's forward pass of that step, so the step follows the gradient of
  ``L_SAC + lambda * KL`` exactly; SB3's code and its critic and entropy losses stay as they are.

BC itself is deterministic (training.bc.model: an MLP fitted by MSE, one action per state),
so pi_BC is defined here, in SAC's own family: the tanh-squashed diagonal Gaussian whose
median is BC's action, pre-tanh mean ``atanh(a_BC)`` (``a_BC`` in SB3's [-1, 1] units, kept
within +-``BOUND``) and a fixed pre-tanh sd ``hr_bc_sd``. Both distributions are the same
bijection (tanh) of a Gaussian, and a KL is unchanged when one bijection is applied to both
(the Jacobian terms cancel), so KL(pi || pi_BC) is exactly the closed-form KL of the two
pre-tanh Gaussians: no sampling, so a regularised step draws nothing from torch's generator.
Only the action dimensions BC defines are regularised (the pedestrian's gaze of VC/VMC has
no BC counterpart): the KL of those marginals, exact too since both are diagonal.
Runs with lambda 0 use none of this (SB3's own buffer, no hook), so they are today's runs bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

BC_INFO = "hr_bc_mean"
"""Key of a transition's ``infos`` entry holding the BC target (pre-tanh mean, (bc_dims,))."""
BOUND = 0.99
"""BC actions at a Box edge (a standing pedestrian's speed 0) are pulled in to +-0.99, a
pre-tanh mean of +-2.65, so that atanh stays finite."""


def bc_pre_tanh_mean(scaled: np.ndarray) -> np.ndarray:
    """BC actions in SB3's [-1, 1] units -> the pre-tanh mean of pi_BC."""
    return np.arctanh(np.clip(scaled, -BOUND, BOUND))


def gaussian_kl(mean: torch.Tensor, log_std: torch.Tensor, bc_mean: torch.Tensor,
                bc_log_std: float) -> torch.Tensor:
    """KL(N(mean, std^2) || N(bc_mean, bc_std^2)) of diagonal Gaussians, per row (summed
    over the columns): log(s_bc / s) + (s^2 + (m - m_bc)^2) / (2 s_bc^2) - 1/2."""
    inv_var_bc = math.exp(-2.0 * bc_log_std)
    per_dim = (bc_log_std - log_std
               + 0.5 * (torch.exp(2.0 * log_std) + (mean - bc_mean) ** 2) * inv_var_bc - 0.5)
    return per_dim.sum(dim=1)


class BCTargetBuffer(ReplayBuffer):
    """SB3's replay buffer plus, per transition, the BC policy's pre-tanh action mean on the
    true state; ``last_batch`` is the (observations, targets) of the last ``sample``.

    The regulariser's settings live here too (``hr_lambda``, ``hr_bc_sd``, ``bc_dims``):
    SB3 saves ``replay_buffer_kwargs`` with the model and pickles the buffer with the
    checkpoint, so every loaded copy (a resume, a learner's child process) knows its loss."""

    def __init__(self, buffer_size: int, observation_space: Any, action_space: Any,
                 device: torch.device | str = "auto", n_envs: int = 1, *, hr_lambda: float,
                 hr_bc_sd: float, bc_dims: int, **kwargs: Any) -> None:
        if n_envs != 1:  # the trainer adds one agent transition at a time
            raise ValueError(f"BCTargetBuffer holds one env's transitions, got n_envs {n_envs}")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, **kwargs)
        self.hr_lambda, self.hr_bc_sd, self.bc_dims = float(hr_lambda), float(hr_bc_sd), int(bc_dims)
        if not 0 < self.bc_dims <= self.action_dim:
            raise ValueError(f"bc_dims must be in 1..{self.action_dim}, got {bc_dims}")
        self.bc_mean = np.zeros((self.buffer_size, self.bc_dims), dtype=np.float32)
        self.last_batch: tuple[torch.Tensor, torch.Tensor] | None = None

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        self.bc_mean[self.pos] = infos[0][BC_INFO]  # before super().add moves pos on
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        data = super()._get_samples(batch_inds, env)
        self.last_batch = (data.observations, self.to_torch(self.bc_mean[batch_inds]))
        return data

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["last_batch"] = None  # a batch's tensors are not part of the saved buffer
        return state


def regularise(model: SAC) -> None:
    """Add the KL term to ``model``'s actor steps if its buffer is a :class:`BCTargetBuffer`
    (once per optimiser; a model without one is left as it is).

    ``train/hr_kl`` in the model's logger is the mean KL over the gradient steps of the last
    ``train()`` call, as SB3 logs its own losses: a new call is told by ``_n_updates``, which
    SB3 advances only after its loop, so both kinds of learner log the same value."""
    opt = model.actor.optimizer
    if not isinstance(model.replay_buffer, BCTargetBuffer) or getattr(opt, "hr_regularised", False):
        return
    actor = model.actor
    call = {"n_updates": -1, "sum": 0.0, "steps": 0}

    def add_kl_gradient(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
        buf = model.replay_buffer  # looked up each step: loading a buffer replaces the object
        assert isinstance(buf, BCTargetBuffer) and buf.last_batch is not None, "sample a batch first"
        obs, bc_mean = buf.last_batch
        with torch.enable_grad():
            mean, log_std, _ = actor.get_action_dist_params(obs)
            k = buf.bc_dims
            kl = gaussian_kl(mean[:, :k], log_std[:, :k], bc_mean, math.log(buf.hr_bc_sd)).mean()
            # Accumulates into the .grad SAC's actor_loss.backward() left: the step then follows
            # the gradient of L_SAC + lambda KL. The graph is the actor's alone (no critic in it).
            (buf.hr_lambda * kl).backward()
        if call["n_updates"] != model._n_updates:
            call.update(n_updates=model._n_updates, sum=0.0, steps=0)
        call["sum"] += float(kl.detach())
        call["steps"] += 1
        model.logger.record("train/hr_kl", call["sum"] / call["steps"])

    opt.register_step_pre_hook(add_kl_gradient)
    opt.hr_regularised = True  # type: ignore[attr-defined]
