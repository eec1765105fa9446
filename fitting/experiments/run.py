"""The two crossing experiments on one policy, as JSON-ready tables (issue 28).

- :func:`gap_acceptance`: the vehicle keeps its speed (25 / 30 / 35 mph by default), gaps
  1-7 s in 0.5 s steps: P(the pedestrian crosses before the vehicle), the crossing onset,
  collisions;
- :func:`encounter`: both agents act, 50 km/h, times to arrival 2-8 s: P(pedestrian first),
  the driver's yield rate, minimum time to collision, PET.

Cells outside the run's scenario extent are refused and listed under ``refused`` with the
message naming the extent (``fitting.experiments.grid.split_inside``); the others run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fitting.experiments.grid import (
    ENCOUNTER_SPEED_KMH,
    EPISODES,
    GAP_SPEEDS_MPH,
    GAPS_S,
    KMH,
    MPH,
    TTAS_S,
    Cell,
    PedestrianStart,
    extent_name,
    grid,
    simulate,
    split_inside,
)
from fitting.experiments.measures import YIELD_FRACTION, encounter_rows, gap_acceptance_rows, per_episode
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.variants import get_variant

STANDING = PedestrianStart()  # the default start: standing 0.3 m behind the kerb
TABLE_FORMAT = "pedmujoco-crossing-experiment"
TABLE_VERSION = 1


def _head(kind: str, policy: JointPolicy, cfg: SimConfig, ped: PedestrianStart, episodes: int,
          seed: int, population: Population | None, refused: dict[Cell, str]) -> dict[str, Any]:
    """What every table says about how it was made."""
    return {"format": TABLE_FORMAT, "format_version": TABLE_VERSION, "experiment": kind,
            "variant": get_variant(policy.variant).name, "right_of_way": cfg.right_of_way,
            "extent": extent_name(cfg.extent), "time_limit_s": cfg.max_time,
            "pedestrian_start": {"behind_kerb_m": ped.behind_kerb, "walking": ped.walking},
            "episodes_per_cell": episodes, "seed": seed,
            "population": None if population is None else {"mu": dict(population.mu),
                                                            "sigma": dict(population.sigma)},
            "refused": [{"speed_mps": c.speed, "gap_s": c.gap, "why": why} for c, why in refused.items()]}


def gap_acceptance(policy: JointPolicy, cfg: SimConfig, speeds_mph: Sequence[float] = GAP_SPEEDS_MPH,
                   gaps_s: Sequence[float] = GAPS_S, ped: PedestrianStart = STANDING,
                   episodes: int = EPISODES, seed: int = 0, population: Population | None = None
                   ) -> dict[str, Any]:
    """The pedestrian of ``policy`` against a vehicle at constant speed (module doc)."""
    cells, refused = split_inside(grid([v * MPH for v in speeds_mph], gaps_s), ped, cfg)
    tr = simulate(policy, cfg, cells, ped, episodes, seed, population, constant_vehicle=True)
    m = per_episode(tr, cfg.geometry, cfg.dims)
    return {**_head("gap-acceptance", policy, cfg, ped, episodes, seed, population, refused),
            "partner": "constant-speed vehicle (pedmujoco.envs.scripted.ConstantSpeed)",
            "rows": gap_acceptance_rows(cells, m, tr.cell)}


def encounter(policy: JointPolicy, cfg: SimConfig, speed_kmh: float = ENCOUNTER_SPEED_KMH,
              ttas_s: Sequence[float] = TTAS_S, ped: PedestrianStart = STANDING,
              episodes: int = EPISODES, seed: int = 0, population: Population | None = None
              ) -> dict[str, Any]:
    """Both agents of ``policy`` (module doc)."""
    cells, refused = split_inside(grid([speed_kmh * KMH], ttas_s), ped, cfg)
    tr = simulate(policy, cfg, cells, ped, episodes, seed, population, constant_vehicle=False)
    m = per_episode(tr, cfg.geometry, cfg.dims)
    return {**_head("encounter", policy, cfg, ped, episodes, seed, population, refused),
            "yield_fraction": YIELD_FRACTION, "rows": encounter_rows(cells, m, tr.cell)}


EXPERIMENTS: dict[str, Callable[..., dict[str, Any]]] = {"gap-acceptance": gap_acceptance,
                                                         "encounter": encounter}
