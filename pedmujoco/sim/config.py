"""The simulation's settings, action ranges, and the random draws of one episode.

Why apart from the batched core: these are plain data that training, fitting and
the data layer build, save and compare without needing the simulator's state.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from pedmujoco.humans.params import EXTRA_PARAM_NAMES, Population
from pedmujoco.task.rewards import RewardConfig
from pedmujoco.task.variants import Variant
from pedmujoco.world.extent import ScenarioExtent
from pedmujoco.world.geometry import AgentDims, SiteGeometry
from pedmujoco.world.start_states import StartSampler, StartState

INITIAL_BELIEFS = ("fixation", "paper")
LEGACY_INITIAL_BELIEF = "paper"
"""What a saved config without ``initial_belief`` (written before the field existed) ran with."""
RIGHTS_OF_WAY = ("zebra", "none")
"""The values of ``SimConfig.right_of_way``; a saved config without it ran as ``"zebra"``."""


@dataclass(frozen=True)
class SimConfig:
    """Everything the paper or docs/design.md fixes about the simulation, one place.

    A training run saves all of it (:meth:`to_dict`) and loads it back
    (:meth:`from_dict`), so a run is evaluated later in the simulation it was trained in,
    whatever the defaults have become since."""

    dt: float = 0.1  # s, control step
    max_time: float = 20.0  # s, truncation; training sets it to extent.time_limit, the
    # rollout evaluator raises it to fit its longest segment (t then saturates past the limit)
    ped_speed_max: float = 2.5  # m/s
    ped_turn_max: float = math.radians(30)  # rad per decision
    gaze_max: float = math.radians(90)  # rad, relative to the body
    veh_accel_min: float = -5.0  # m/s^2
    veh_accel_max: float = 3.0  # m/s^2
    ped_speed_belief_sd: float = 0.3  # m/s, initial belief sd of the pedestrian's speed
    veh_speed_belief_sd: float = 1.5  # m/s, initial belief sd of the vehicle's speed
    initial_belief: str = "fixation"
    """How the pedestrian's initial belief of the vehicle's position is formed (acuity variants):
    "fixation" = from a look at the vehicle (the gaze at reset points at it, as far as the gaze
    range allows; sd = eq. (1) x eq. (2) at the remaining eccentricity); "paper" = the paper's
    literal reading, gaze 0 (straight ahead). docs/environment.md "Initial belief"."""
    ped_accel_sd: float = 1.0  # m/s^2, Kalman process noise for a pedestrian target
    veh_accel_sd: float = 2.0  # m/s^2, Kalman process noise for a vehicle target
    geometry: SiteGeometry = field(default_factory=SiteGeometry)
    dims: AgentDims = field(default_factory=AgentDims)
    reward: RewardConfig = field(default_factory=RewardConfig)
    extent: ScenarioExtent = field(default_factory=ScenarioExtent)
    # the scenario's extent: start-state bounds, observation ranges (runs without one: default)
    right_of_way: str = "zebra"
    """Who has priority at the crossing: "zebra" = the pedestrian (the driver's non-yield
    penalty, the pedestrian's off-zebra cost; every run before the setting), "none" = nobody
    (both terms 0, no stripes drawn: a plain road). Not observed: each setting is trained on
    its own (docs/environment.md "Right of way")."""
    context_k: int = 0
    """How many context pedestrians (replayed road users, issue 31) the driver observes: the
    nearest ``context_k`` ahead in its lane, padded and masked. 0 = a run without context (no
    context features, no context bodies; ``reset`` refuses context); saved only when > 0, so
    a run without context saves the settings of before (docs/environment.md "Context road users")."""

    def __post_init__(self) -> None:
        if isinstance(self.context_k, bool) or int(self.context_k) != self.context_k or self.context_k < 0:
            raise ValueError(f"SimConfig.context_k must be an integer >= 0, got {self.context_k!r}")
        object.__setattr__(self, "context_k", int(self.context_k))
        if self.initial_belief not in INITIAL_BELIEFS:
            raise ValueError(f"SimConfig.initial_belief must be one of {INITIAL_BELIEFS}, "
                             f"got {self.initial_belief!r}")
        if self.right_of_way not in RIGHTS_OF_WAY:
            raise ValueError(f"SimConfig.right_of_way must be one of {RIGHTS_OF_WAY}, "
                             f"got {self.right_of_way!r}")

    @property
    def max_steps(self) -> int:
        return int(round(self.max_time / self.dt))

    def reward_in_force(self) -> RewardConfig:
        """The reward the simulator pays: ``reward`` under "zebra" (the same object, so the
        arithmetic is today's bit for bit), with the two crossing-priority terms (``nonyield``,
        ``off_crossing``) 0 under "none"; ``reward`` itself is saved unchanged either way."""
        if self.right_of_way == "zebra":
            return self.reward
        return dataclasses.replace(self.reward, nonyield=0.0, off_crossing=0.0)

    def to_dict(self) -> dict[str, Any]:
        """Every field, the nested geometry / dims / reward as their own mappings (JSON-ready);
        ``context_k`` only when > 0 (a run without context saves what it saved before)."""
        d = dataclasses.asdict(self)
        if not self.context_k:
            del d["context_k"]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "sim config") -> SimConfig:
        """Inverse of :meth:`to_dict`. Missing fields take today's defaults (older runs saved
        fewer: a run without ``extent`` has the default one, one without ``right_of_way`` is
        "zebra"), except ``initial_belief``, which takes the reading those runs were trained with
        (``LEGACY_INITIAL_BELIEF``); unknown fields are an error naming ``where`` and the field."""
        nested: dict[str, type] = {"geometry": SiteGeometry, "dims": AgentDims, "reward": RewardConfig,
                                   "extent": ScenarioExtent}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(known)}")
        kw: dict[str, Any] = {"initial_belief": LEGACY_INITIAL_BELIEF}
        for name, value in d.items():
            if name == "initial_belief":
                if value not in INITIAL_BELIEFS:
                    raise ValueError(f"{where}.initial_belief: expected one of {INITIAL_BELIEFS}, "
                                     f"got {value!r}")
                kw[name] = value
            elif name == "right_of_way":
                if value not in RIGHTS_OF_WAY:
                    raise ValueError(f"{where}.right_of_way: expected one of {RIGHTS_OF_WAY}, "
                                     f"got {value!r}")
                kw[name] = value
            elif name == "context_k":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ValueError(f"{where}.context_k: expected an integer >= 0, got {value!r}")
                kw[name] = value
            elif name in nested:
                kw[name] = _nested_from_dict(nested[name], value, f"{where}.{name}")
            else:
                try:
                    kw[name] = float(value)
                except (TypeError, ValueError):
                    raise ValueError(f"{where}.{name}: expected a number, got {value!r}") from None
        return cls(**kw)


def _nested_from_dict(cls: type, d: Any, where: str) -> Any:
    """A frozen dataclass of floats from a mapping; errors name ``where`` and the field."""
    if cls is SiteGeometry:
        return SiteGeometry.from_dict(d, where=where)
    if cls is ScenarioExtent:
        return ScenarioExtent.from_dict(d, where=where)
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(d).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(known)}")
    try:
        return cls(**{k: float(v) for k, v in d.items()})
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from e


class ActionBounds(NamedTuple):
    """Physical action ranges; actions outside them are clipped."""

    ped_low: np.ndarray  # speed (m/s), heading change (rad)[, gaze (rad, relative to the body)]
    ped_high: np.ndarray
    veh_low: np.ndarray  # target acceleration (m/s^2), shape (1,)
    veh_high: np.ndarray


def action_bounds(variant: Variant, cfg: SimConfig) -> ActionBounds:
    """The action Box of each agent: gaze is an action only in variants with acuity."""
    k = 3 if variant.acuity else 2
    return ActionBounds(
        np.array([0.0, -cfg.ped_turn_max, -cfg.gaze_max][:k]),
        np.array([cfg.ped_speed_max, cfg.ped_turn_max, cfg.gaze_max][:k]),
        np.array([cfg.veh_accel_min]), np.array([cfg.veh_accel_max]),
    )


class EpisodeDraws(NamedTuple):
    """Every random number of one episode, drawn at reset."""

    population: Population
    individual: dict[str, float]  # nu_ped, w_ped (pedestrian); nu_veh, w_veh (vehicle); the opt-in ones
    start: StartState
    belief_z: np.ndarray  # (6,) standard normals for the initial beliefs
    noise_z: np.ndarray  # (max_steps + 1, 3) observation noise per step, columns as PERCEIVED
    context_noise_z: np.ndarray | None = None  # (max_steps + 1, P, 2): the driver's observation
    # noise per step of each of P context pedestrians (x, y); None: drawn without context
    context_belief_z: np.ndarray | None = None  # (P, 2): its initial velocity belief (vx, vy)

    def value(self, name: str) -> float:
        """A parameter (``nu_ped``) or a population statistic (``mu_nu_ped``, ``sigma_w_veh``)."""
        for prefix, table in (("mu_", self.population.mu), ("sigma_", self.population.sigma)):
            if name.startswith(prefix):
                return float(table[name[len(prefix):]])
        return float(self.individual[name])


def draw_episode(
    rng: np.random.Generator,
    sampler: StartSampler,
    n_steps: int,
    population: Population | None = None,
    start: StartState | None = None,
    n_context_peds: int = 0,
) -> EpisodeDraws:
    """Draw one episode in a fixed order from its generator (seeding contract).
    ``n_context_peds``: the number of context pedestrians the episode replays
    (``ContextReplay.n_peds``); their noise is drawn after everything else, so the draws of an
    episode without context are unchanged."""
    pop = population if population is not None else Population.sample(rng)
    indiv = pop.draw_individual(rng)
    st = start if start is not None else sampler.sample(rng)
    belief_z = rng.standard_normal(6)
    noise_z = rng.standard_normal((n_steps + 1, 3))
    # The opt-in parameters last, so the draws above are those of the paper's variants.
    if population is None:
        pop = pop.with_sampled_extras(rng)
    indiv = {**indiv, **pop.draw_individual(rng, EXTRA_PARAM_NAMES)}
    if not n_context_peds:
        return EpisodeDraws(pop, indiv, st, belief_z, noise_z)
    ctx_z = rng.standard_normal((n_steps + 1, n_context_peds, 2))
    return EpisodeDraws(pop, indiv, st, belief_z, noise_z, ctx_z, rng.standard_normal((n_context_peds, 2)))
