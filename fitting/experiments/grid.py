"""The classic crossing experiments (issue 28): a grid of vehicle speeds and gaps or times to
arrival, each cell a batch of seeded episodes, all stepped at once through one ``BatchSim``.

Why a grid of controlled starts and not the training distribution: road-user research
validates a crossing model on controlled experiments (pedestrian simulators, CAVE labs): a
pedestrian waiting at the kerb on the zebra's centre line, a vehicle at a fixed speed whose
gap (time to arrival) is varied. The same cells run on any policy (a SAC run, BC, a fitted
population), so their curves compare.

Conventions (docs/environment.md "Crossing experiments"):

- the vehicle's centre starts ``gap x speed`` m upstream of the crossing point (x = 0), so
  at constant speed it reaches the pedestrian's path after ``gap`` s;
- the pedestrian starts ``PedestrianStart.behind_kerb`` m behind the near kerb at x = 0,
  heading straight across, standing or walking at ``WALK_SPEED``;
- a start outside the run's scenario extent is refused (never simulated), with a message
  naming the extent: the policy never saw such a vehicle, and its observations saturate.

``gap-acceptance`` holds the vehicle at constant speed (``pedmujoco.envs.scripted.ConstantSpeed``);
``encounter`` lets both agents act. Measures: :mod:`fitting.experiments.measures`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from data.derived.start_extent import describe, outside_extent
from fitting.evaluation.rollout_seeds import seeded_policy_sampling
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.envs.scripted import ConstantSpeed
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.batch_reset import reset_many
from pedmujoco.task.variants import get_variant
from pedmujoco.world.extent import EXTENT_PRESETS, ScenarioExtent
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState, check_start_state

MPH = 0.44704  # m/s per mile per hour
KMH = 1.0 / 3.6  # m/s per km/h
WALK_SPEED = 1.3  # m/s, a walking start's speed
GAP_SPEEDS_MPH = (25.0, 30.0, 35.0)
GAPS_S = tuple(float(g) for g in np.arange(1.0, 7.0 + 1e-9, 0.5))
ENCOUNTER_SPEED_KMH = 50.0
TTAS_S = tuple(float(g) for g in np.arange(2.0, 8.0 + 1e-9, 0.5))
EPISODES = 100
"""Episodes per cell by default: a 95 % Wilson interval of a share near 0.5 is then +-0.1."""


class ExperimentError(ValueError):
    """Bad input to an experiment (a grid no cell of which is inside the run's extent, ...)."""


@dataclass(frozen=True)
class PedestrianStart:
    """Where and how the pedestrian starts every episode."""

    behind_kerb: float = 0.3
    """m behind the near kerb, on the zebra's centre line (x = 0)."""
    walking: bool = False
    """False: standing (speed 0); True: walking straight across at WALK_SPEED."""


@dataclass(frozen=True)
class Cell:
    """One condition of the grid."""

    speed: float  # m/s, the vehicle's start speed
    gap: float  # s, gap (gap acceptance) or time to arrival (encounter) at the start

    @property
    def veh_x(self) -> float:
        """m: the vehicle centre's start, gap x speed upstream of the crossing point."""
        return self.gap * self.speed


def grid(speeds: Sequence[float], gaps: Sequence[float]) -> list[Cell]:
    """Every (speed m/s, gap s) pair, speeds outer."""
    return [Cell(float(v), float(g)) for v in speeds for g in gaps]


def start_state(cell: Cell, ped: PedestrianStart, cfg: SimConfig) -> StartState:
    """The start of every episode of ``cell`` (module doc)."""
    g = cfg.geometry
    return StartState(ped_x=0.0, ped_y=g.kerb_near_y - ped.behind_kerb,
                      ped_speed=WALK_SPEED if ped.walking else 0.0, ped_heading=0.0,
                      veh_x=cell.veh_x, veh_speed=cell.speed)


def extent_name(e: ScenarioExtent) -> str:
    """'leeds (approach_length 115 m, veh_speed_limit 20 m/s)' or 'custom (...)'."""
    name = next((k for k, v in EXTENT_PRESETS.items() if v == e), "custom")
    return f"{name} (approach_length {e.approach_length:g} m, veh_speed_limit {e.veh_speed_limit:g} m/s)"


def refusal(cell: Cell, start: StartState, extent: ScenarioExtent) -> str | None:
    """Why ``cell`` is not simulated in ``extent`` (None: it is inside)."""
    counts = outside_extent([start], extent)
    if not counts:
        return None
    return (f"{cell.speed:.2f} m/s x {cell.gap:g} s: the vehicle would start {cell.veh_x:.1f} m "
            f"upstream, outside the run's scenario extent {extent_name(extent)}: "
            f"{describe(counts, 1, extent)}")


def split_inside(cells: Sequence[Cell], ped: PedestrianStart, cfg: SimConfig
                 ) -> tuple[list[Cell], dict[Cell, str]]:
    """The cells inside the run's extent, and the refused ones with their messages; a grid
    of refused cells only, or a start no reset accepts, is an ExperimentError."""
    inside, refused = [], {}
    for c in cells:
        st = start_state(c, ped, cfg)
        why = refusal(c, st, cfg.extent)  # first: an extent never reaches past the reset limits
        if why is not None:
            refused[c] = why
            continue
        try:
            check_start_state(st)
        except ValueError as e:
            raise ExperimentError(f"{c.speed:.2f} m/s x {c.gap:g} s: {e}") from None
        inside.append(c)
    if not inside:
        first = next(iter(refused.values()))
        raise ExperimentError(f"every cell is outside the run's extent; first: {first}")
    return inside, refused


def episode_seed(seed: int, cell: Cell, i: int) -> list[int]:
    """The seed of episode ``i`` of ``cell``: by the cell's values (mm/s, ms), not its place in
    the grid, so a cell gives the same episodes whatever grid it is run in."""
    return [int(seed), int(round(cell.speed * 1000)), int(round(cell.gap * 1000)), int(i)]


@dataclass
class Trajectories:
    """States of every episode at every step, (N, T + 1) arrays from the start; the last
    state is held after an episode ends."""

    dt: float  # s
    cell: np.ndarray  # (N,) int, index into the cells run
    ped_x: np.ndarray  # m
    ped_y: np.ndarray  # m
    veh_x: np.ndarray  # m, vehicle centre
    veh_speed: np.ndarray  # m/s
    collided: np.ndarray  # (N,) bool


def simulate(policy: JointPolicy, cfg: SimConfig, cells: Sequence[Cell], ped: PedestrianStart,
             episodes: int, seed: int, population: Population | None = None,
             constant_vehicle: bool = False) -> Trajectories:
    """``episodes`` seeded episodes per cell, all in one batch, sampled (stochastic) actions as
    the paper's rollouts. ``population`` None: each episode draws its own from the paper's
    ranges, as in training. ``constant_vehicle``: the vehicle keeps its speed (ConstantSpeed)."""
    variant = get_variant(policy.variant)
    n = len(cells) * episodes
    sim = BatchSim(n, variant, cfg)
    sampler = EmbeddedStartSampler(cfg.geometry, extent=cfg.extent)
    draws = [draw_episode(np.random.default_rng(episode_seed(seed, c, i)), sampler, cfg.max_steps,
                          population, start_state(c, ped, cfg))
             for c in cells for i in range(episodes)]
    reset_many(sim, np.arange(n), draws)
    partner = ConstantSpeed(variant, cfg) if constant_vehicle else None
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("ped_x", "ped_y", "veh_x", "veh_speed")}

    def record() -> None:
        now = {"ped_x": sim.ped.x, "ped_y": sim.ped.y, "veh_x": sim.veh.x, "veh_speed": sim.veh.speed}
        for k, v in rows.items():
            v.append(now[k].copy())

    record()
    with seeded_policy_sampling(seed):
        while not sim.ended.all():
            o_ped, o_veh = sim.observe()
            a_ped, a_veh = policy.act(o_ped, o_veh, deterministic=False)
            if partner is not None:
                a_veh = partner.act(o_ped, o_veh)[1]
            sim.step(a_ped, a_veh)
            record()
    cell_idx = np.repeat(np.arange(len(cells)), episodes)
    arrays = {k: np.stack(v, axis=1) for k, v in rows.items()}
    return Trajectories(dt=cfg.dt, cell=cell_idx, ped_x=arrays["ped_x"], ped_y=arrays["ped_y"],
                        veh_x=arrays["veh_x"], veh_speed=arrays["veh_speed"], collided=sim.collided.copy())
