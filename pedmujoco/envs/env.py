"""``CrossingEnv``: the two-agent PettingZoo ``ParallelEnv`` (paper, "Reinforcement learning problem").

A thin dict-API wrapper over :class:`pedmujoco.sim.batch.BatchSim` with one episode.
Actions are physical and clipped to their Box (documented in docs/environment.md):

- pedestrian: ``[speed (m/s), heading change (rad)]`` and, in variants with gaze,
  ``gaze (rad, relative to the body)``;
- vehicle: ``[target acceleration (m/s^2)]``.

An agent that reaches its goal leaves ``env.agents``; the episode ends when both have
left, on a collision (both terminate) or at the time limit (both truncate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, EpisodeDraws, SimConfig, action_bounds, draw_episode
from pedmujoco.sim.context import context_noise_count
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import (
    EmbeddedStartSampler,
    StartSampler,
    as_start_state,
    check_start_state,
)

PED, VEH = "pedestrian", "vehicle"
RENDER_MODES = ("rgb_array",)  # no "human": these machines have no display (docs/ecosystem.md)


def action_spaces(variant: Variant, cfg: SimConfig) -> dict[str, spaces.Box]:
    b = action_bounds(variant, cfg)
    return {
        PED: spaces.Box(b.ped_low.astype(np.float32), b.ped_high.astype(np.float32)),
        VEH: spaces.Box(b.veh_low.astype(np.float32), b.veh_high.astype(np.float32)),
    }


def validate_action(agent: str, action: Any, space: spaces.Box) -> np.ndarray:
    """Check one agent's action; out-of-range values are clipped later, bad ones raise."""
    try:
        a = np.asarray(action, dtype=np.float64)
        if a.ndim != 1:
            a = a.reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action for agent {agent!r} is not numeric: {e}") from None
    if a.shape != space.shape:
        raise ValueError(
            f"action for agent {agent!r} has shape {np.shape(action)}, expected {space.shape}")
    if not all(map(math.isfinite, a.tolist())):  # ~5x cheaper than np.isfinite on 3 numbers
        raise ValueError(f"action for agent {agent!r} contains NaN or inf: {a.tolist()}")
    return a


def check_seed(seed: object) -> int | None:
    """``reset(seed=...)``: None or an integer >= 0 (what numpy's generators take);
    anything else is a ValueError naming ``seed`` instead of a numpy traceback."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"reset(seed=...) must be an integer >= 0 or None, got {seed!r}")
    if seed < 0:
        raise ValueError(f"reset(seed=...) must be an integer >= 0 or None, got {seed}")
    return int(seed)


RESET_OPTIONS = ("start_state", "population", "context")
"""The keys ``reset(options=...)`` understands."""
PROBE_OPTIONS = ("options",)
"""Keys tolerated and ignored: PettingZoo's API test probes ``reset(options={"options": 1})``."""


def check_reset_options(options: object) -> Mapping[str, Any]:
    """``reset(options=...)``: None or a dict of ``RESET_OPTIONS`` keys.

    Why strict: a misspelt key (``"start_sate"``) used to give a plain random reset, an
    episode from the wrong start state with nothing said, and a string or list an
    AttributeError. Unknown keys are a ValueError naming the key and the known ones."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset(options=...) must be a dict (keys {', '.join(RESET_OPTIONS)}) "
                         f"or None, got {type(options).__name__} {options!r:.60}")
    for key in options:
        if key not in RESET_OPTIONS and key not in PROBE_OPTIONS:
            raise ValueError(f"unknown reset option {key!r}; known: {', '.join(RESET_OPTIONS)}")
    return options


def _check_context(context: object, context_k: int) -> ContextReplay | None:
    """``reset(options={"context": ...})``: a ``ContextReplay``, only in a run with context."""
    if context is None:
        return None
    if not context_k:
        raise ValueError("reset option 'context' in a run without context: set SimConfig.context_k > 0")
    if not isinstance(context, ContextReplay):
        raise ValueError(f"reset option 'context' must be a ContextReplay, got {type(context).__name__}")
    context.check()
    return context


class CrossingEnv(ParallelEnv):
    """Pedestrian and vehicle at a zebra crossing, under the variant's human constraints.

    Args:
        variant: "NC", "MC", "VC", "VMC" or an ablation in ``pedmujoco.task.variants.VARIANTS``.
        config: simulation settings (geometry, dt, ranges, rewards).
        start_sampler: source of start states (default: the embedded generator; a data
            set's ``StartStateKDE`` also fits).
        population: fix the population (mu, sigma) instead of drawing it per episode.
        render_mode: None (default: no renderer is ever created, nothing is paid per
            step) or "rgb_array": ``render()`` returns the current state as an
            (height, width * views, 3) uint8 image (docs/ecosystem.md).
        render_view: the view(s) ``render()`` shows: "top" (default), "pedestrian",
            "driver", or several ("top,pedestrian" or a list) side by side. The
            attribute ``render_view`` may be changed between calls.
        render_width, render_height: px per view.
    """

    # PettingZoo's ParallelEnv convention: render_modes and render_fps (frames per
    # simulated second, 1 / dt; the instance's own dt overrides this default's 0.1 s).
    metadata = {"name": "pedmujoco_crossing_v0", "render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        variant: str | Variant = "VMC",
        config: SimConfig | None = None,
        start_sampler: StartSampler | None = None,
        population: Population | None = None,
        scene: CrossingScene | None = None,
        render_mode: str | None = None,
        render_view: str | Sequence[str] = "top",
        render_width: int = 320,  # px
        render_height: int = 240,  # px
    ) -> None:
        self.variant = get_variant(variant)
        self.config = config or SimConfig()
        self.metadata = dict(type(self).metadata, render_fps=1.0 / self.config.dt)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {render_mode!r} is not supported; "
                             f"render_modes: {RENDER_MODES} or None")
        self.render_mode = render_mode
        self.render_view = render_view
        self.render_size = (int(render_width), int(render_height))
        self._renderer: Any = None  # pedmujoco.envs.env_render.LiveRenderer, made by the first render()
        self._context: ContextReplay | None = None  # the episode's replayed road users
        if render_mode is not None:
            from pedmujoco.envs.env_render import parse_render_views

            parse_render_views(render_view)  # a bad view name fails here, not at the first frame
        self.sim = BatchSim(1, self.variant, self.config, scene)
        self.start_sampler = start_sampler or EmbeddedStartSampler(self.config.geometry,
                                                                    extent=self.config.extent)
        self.population = population
        self.possible_agents = [PED, VEH]
        self.agents: list[str] = []
        self._action_spaces = action_spaces(self.variant, self.config)
        self._idle_actions = {a: np.zeros((1,) + sp.shape) for a, sp in self._action_spaces.items()}
        self._observation_spaces = {
            PED: spaces.Box(0.0, 1.0, (len(self.sim.ped_norm.names),), np.float32),
            VEH: spaces.Box(0.0, 1.0, (len(self.sim.veh_norm.names),), np.float32),
        }
        self.rng: np.random.Generator = np.random.default_rng()
        self.draws: EpisodeDraws | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    # ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Options: ``start_state`` (a StartState, checked by ``check_start_state``),
        ``population`` (a Population) and, in a run with context (``SimConfig.context_k > 0``),
        ``context`` (a ``ContextReplay`` on this env's grid). ``seed``: None or an integer >= 0.

        Everything is checked before anything changes (``check_reset_options``): a refused
        reset leaves the episode under way, and the random stream, as they were.
        """
        opts = check_reset_options(options)
        pop = opts.get("population", self.population)
        if pop is not None and not isinstance(pop, Population):
            raise ValueError(f"reset option 'population' must be a Population, got {type(pop)}")
        seed = check_seed(seed)
        start = opts.get("start_state")
        if start is not None:
            start = check_start_state(as_start_state(start))
        context = _check_context(opts.get("context"), self.config.context_k)
        if seed is not None or self.draws is None:
            self.rng = np.random.default_rng(seed)
        draws = self.draws = draw_episode(self.rng, self.start_sampler, self.config.max_steps,
                                  population=pop, start=start,
                                  n_context_peds=context_noise_count(self.variant, context))
        self.sim.reset_one(0, draws, context)
        self._context = context  # what render() draws
        ind = draws.individual  # constant over the episode: built once for the infos
        self._params = {PED: {"nu_ped": ind["nu_ped"], "w_ped": ind["w_ped"]},
                        VEH: {"nu_veh": ind["nu_veh"], "w_veh": ind["w_veh"]}}
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos(None)

    def step(self, actions: dict[str, Any]):
        for agent in actions:
            if agent not in self.possible_agents:
                raise ValueError(f"unknown agent {agent!r} in actions; agents: {self.possible_agents}")
        live = list(self.agents)
        if self.draws is None:
            raise RuntimeError("step() called before the first reset(); call reset() first")
        if not live:
            raise RuntimeError("step() called after the episode ended; call reset()")
        acts = dict(self._idle_actions)  # an agent that has left is frozen; its action is unused
        for agent in live:
            if agent not in actions:
                raise ValueError(f"missing action for live agent {agent!r}")
            acts[agent] = validate_action(agent, actions[agent], self._action_spaces[agent])[None]
        info = self.sim.step(acts[PED], acts[VEH])
        obs = self._observations()
        rewards = {PED: float(info.ped_reward[0]), VEH: float(info.veh_reward[0])}
        trunc = bool(info.truncated[0])
        done = {PED: bool(info.ped_done[0]), VEH: bool(info.veh_done[0])}
        infos = self._infos(info)
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for name in live:
            out_obs[name], out_rew[name], out_info[name] = obs[name], rewards[name], infos[name]
            out_term[name], out_trunc[name] = done[name] and not trunc, trunc
        self.agents = [name for name in live if not done[name]]
        return out_obs, out_rew, out_term, out_trunc, out_info

    # ------------------------------------------------------------------------------
    def _observations(self) -> dict[str, np.ndarray]:
        o_ped, o_veh = self.sim.observe()
        return {PED: o_ped[0].astype(np.float32), VEH: o_veh[0].astype(np.float32)}

    def _infos(self, info) -> dict[str, dict]:
        s = self.sim
        common = {
            "t": float(s.t[0]),
            "collision": bool(s.collided[0]),
            "ped_at_goal": bool(s.ped.done[0] and not s.collided[0]),
            "veh_at_goal": bool(s.veh.done[0] and not s.collided[0]),
        }
        if s.context is not None:  # runs with context: the vehicle hit a replayed road user
            common["context_collision"] = bool(s.context.collided[0])
        ped = dict(common, params=dict(self._params[PED]))
        veh = dict(common, params=dict(self._params[VEH]))
        if info is not None:
            ped["reward_terms"] = {k: v.item() for k, v in info.ped_terms.items()}
            veh["reward_terms"] = {k: v.item() for k, v in info.veh_terms.items()}
        return {PED: ped, VEH: veh}

    def state(self) -> np.ndarray:
        s = self.sim
        return np.array([s.ped.x[0], s.ped.y[0], s.gait.speed[0], s.ped.heading[0], s.ped.gaze[0],
                         s.veh.x[0], s.veh.y[0], s.veh.speed[0], s.veh.accel[0], s.t[0]])

    def render(self) -> np.ndarray | None:
        """The current state from ``render_view`` as an RGB uint8 array, or None when
        ``render_mode`` is None (PettingZoo/Gymnasium convention)."""
        if self.render_mode is None:
            return None
        from pedmujoco.envs.env_render import LiveRenderer, parse_render_views

        views = parse_render_views(self.render_view)
        if self._renderer is None:
            self._renderer = LiveRenderer(self.sim, *self.render_size)
        self._renderer.set_context(self._context)
        return self._renderer.frame(views)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
