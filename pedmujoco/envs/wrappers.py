"""Single-agent Gymnasium views of the crossing: one agent learns, the other is a fixed partner.

Why: users arrive with single-agent algorithms (PPO, CleanRL scripts, SB3's
``learn()``) and want one agent trained against a fixed partner (a trained run, a
BC model, a scripted driver). :func:`single_agent` wraps :class:`CrossingEnv`:
the learner's observation and action spaces are its own (normalised observation
in [0, 1], physical action Box), the partner is any ``pedmujoco.envs.policy.JointPolicy``
(only its own half of ``act`` is used) or the name of a scripted partner
(:mod:`pedmujoco.envs.scripted`). The learner's episode ends when it leaves the env
(goal, collision, time limit); the partner stops acting when it leaves.

Registered ids (on import of ``pedmujoco``: :mod:`pedmujoco.envs.registration`), one per variant
``V`` in ``pedmujoco.task.variants.VARIANTS``::

    gymnasium.make("pedmujoco/Pedestrian-VMC-v0")             # partner: "idm" driver
    gymnasium.make("pedmujoco/Vehicle-VMC-v0")                # partner: "straight" pedestrian
    gymnasium.make("pedmujoco/Pedestrian-VMC-v0", partner=load_run("runs/x"))

This module never loads runs itself (``training.loader.load_run`` does): the
simulator package does not depend on the training package.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from pedmujoco.envs import registration
from pedmujoco.envs.env import PED, VEH, CrossingEnv, check_reset_options, check_seed
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.envs.scripted import scripted_partner
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.world.start_states import StartSampler

AGENTS = (PED, VEH)
DEFAULT_PARTNER = {PED: "idm", VEH: "straight"}
"""Partner of each learner when none is given: the yielding IDM driver for a learning
pedestrian, the pedestrian who walks to the zebra and across for a learning driver."""


class SingleAgentCrossingEnv(gym.Env):
    """One agent of :class:`CrossingEnv` as a ``gymnasium.Env``, the other a fixed partner.

    Args:
        variant: a name in ``pedmujoco.task.variants.VARIANTS`` or a Variant.
        agent: "pedestrian" or "vehicle", the learner.
        partner: a JointPolicy (``training.loader.load_run(...)``, a BC model, a scripted
            policy) or a scripted partner's name ("idm", "straight", "constant").
            Default: ``DEFAULT_PARTNER[agent]``.
        partner_deterministic: act the partner deterministically (default), so an
            episode is a function of the reset seed and the learner's actions.
        config, start_sampler, population: as for ``CrossingEnv``; ``config`` defaults to
            the partner's ``sim_config`` when it has one (a trained run's site and dt).
        render_mode, render_view, render_width, render_height: as for ``CrossingEnv``.
    """

    metadata = CrossingEnv.metadata

    def __init__(
        self,
        variant: str | Variant = "VMC",
        agent: str = PED,
        partner: JointPolicy | str | None = None,
        partner_deterministic: bool = True,
        config: SimConfig | None = None,
        start_sampler: StartSampler | None = None,
        population: Population | None = None,
        render_mode: str | None = None,
        render_view: str | Sequence[str] = "top",
        render_width: int = 320,  # px
        render_height: int = 240,  # px
    ) -> None:
        if agent not in AGENTS:
            raise ValueError(f"agent must be one of {AGENTS}, got {agent!r}")
        v = get_variant(variant)
        chosen = DEFAULT_PARTNER[agent] if partner is None else partner
        if config is None:
            config = getattr(chosen, "sim_config", None) or SimConfig()
        policy: JointPolicy = scripted_partner(chosen, v, config) if isinstance(chosen, str) else chosen
        _check_partner(policy, v, config)
        self.agent, self.other = agent, VEH if agent == PED else PED
        self.partner = policy
        self.partner_deterministic = bool(partner_deterministic)
        self.env = CrossingEnv(v, config, start_sampler, population, render_mode=render_mode,
                               render_view=render_view, render_width=render_width,
                               render_height=render_height)
        self.variant = v
        self.metadata = self.env.metadata
        self.render_mode = render_mode
        self.observation_space = self.env.observation_space(agent)
        self.action_space = self.env.action_space(agent)
        self._last_obs: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Options as ``CrossingEnv.reset``: ``start_state``, ``population``; unknown keys and
        options that are not a dict are a ValueError, and the refused reset changes nothing
        (so it is checked here before Gymnasium's own ``reset`` reseeds ``np_random``)."""
        check_reset_options(options)
        check_seed(seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        super().reset(seed=seed)
        self._last_obs = dict(obs)
        return obs[self.agent], infos[self.agent]

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.env.draws is None:  # the wording of CrossingEnv.step
            raise RuntimeError("step() called before the first reset(); call reset() first")
        if self.agent not in self.env.agents:
            raise RuntimeError("step() called after the learner's episode ended; call reset()")
        actions = {self.agent: action}
        if self.other in self.env.agents:
            a_ped, a_veh = self.partner.act(self._last_obs[PED][None], self._last_obs[VEH][None],
                                            deterministic=self.partner_deterministic)
            actions[self.other] = np.asarray(a_ped if self.other == PED else a_veh, float).reshape(-1)
        obs, rew, term, trunc, infos = self.env.step(actions)
        self._last_obs.update(obs)
        info = dict(infos[self.agent])
        if self.other in rew:
            info["partner_reward"] = rew[self.other]
        return obs[self.agent], rew[self.agent], term[self.agent], trunc[self.agent], info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def _check_partner(partner: Any, variant: Variant, config: SimConfig) -> None:
    if not isinstance(partner, JointPolicy):
        raise TypeError(f"partner must follow pedmujoco.envs.policy.JointPolicy (variant, dt, act) or be "
                        f"a scripted partner's name, got {type(partner).__name__}")
    pv = get_variant(partner.variant)
    if pv.name != variant.name:
        raise ValueError(f"partner was made for variant {pv.name}, not {variant.name}: its "
                         "observations would have other features")
    if not np.isclose(partner.dt, config.dt):
        raise ValueError(f"partner acts at dt = {partner.dt} s but the env steps at {config.dt} s")


def single_agent(variant: str | Variant = "VMC", agent: str = PED,
                 partner: JointPolicy | str | None = None, **kwargs: Any) -> SingleAgentCrossingEnv:
    """One agent's ``gymnasium.Env`` against a fixed partner (see :class:`SingleAgentCrossingEnv`)."""
    return SingleAgentCrossingEnv(variant, agent, partner, **kwargs)


def env_id(agent: str, variant: str) -> str:
    """Registered id: ``pedmujoco/Pedestrian-VMC-v0``, ``pedmujoco/Vehicle-NC-v0``."""
    return registration.env_id(agent, get_variant(variant).name)


registration.register_all()  # already done by ``import pedmujoco``; idempotent
