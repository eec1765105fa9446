"""The scenario's extent: how far upstream and how fast the vehicle starts, the pedestrian
zone and the time limit (docs/environment.md "Scenario extent").

Why one object: the start-state bounds of the data KDE (``data.derived.kde.PhysicalBounds``), the
embedded sampler's ranges (``pedmujoco.world.start_states``), the observation normalisation of the
distance, speed and time features (``pedmujoco.task.observations``) and the training time limit
all follow from it, so a site with a longer approach or faster traffic changes one value,
and a run saves it with its ``SimConfig``. The defaults are the paper's setting (the values
these places held as separate constants before): a vehicle 10-30 m upstream at 4-13 m/s,
start states accepted up to 30 m and 20 m/s, a 20 m pedestrian zone, 20 s episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

# Plausibility limits of a start state (SI), also the extent's upper bounds. Loose on
# purpose: real pedestrians start 13 m behind the kerb and run at 3 m/s (DUT), beyond the
# observation tables, which saturate but still work. What they refuse is a unit slip or a
# garbage value. ``pedmujoco.world.start_states.START_LIMITS`` is this table.
PHYSICAL_LIMITS: dict[str, tuple[float, float]] = {
    "ped_x": (-100.0, 100.0),  # m from the crossing point; the road model is 80 m long
    "ped_y": (-100.0, 100.0),  # m
    "veh_x": (-120.0, 120.0),  # m: 8 s at 50 km/h is 111 m (the leeds experiments)
    "ped_speed": (0.0, 12.5),  # m/s, above the fastest human sprint
    "veh_speed": (0.0, 60.0),  # m/s, the canonical format's MAX_SPEED
    "veh_accel": (-10.0, 10.0),  # m/s^2, about 1 g: beyond what brakes or engines give
}

MAX_TIME_LIMIT = 600.0
"""s: the longest episode an extent may ask for. A data set's derived time limit stays below
about 165 s (a vehicle 100 m out at the 1 m/s that counts, x 1.5 x 1.1); each env holds its
noise for every step of the episode, so 1e9 s would be a MemoryError, not a run."""

EXTENT_LIMITS: dict[str, tuple[float, str, str]] = {
    "approach_length": (PHYSICAL_LIMITS["veh_x"][1], "m", "start_state.veh_x"),
    "approach_min": (PHYSICAL_LIMITS["veh_x"][1], "m", "start_state.veh_x"),
    "veh_x_obs_margin": (PHYSICAL_LIMITS["veh_x"][1], "m", "start_state.veh_x"),
    "veh_speed_min": (PHYSICAL_LIMITS["veh_speed"][1], "m/s", "start_state.veh_speed"),
    "veh_speed_max": (PHYSICAL_LIMITS["veh_speed"][1], "m/s", "start_state.veh_speed"),
    "veh_speed_limit": (PHYSICAL_LIMITS["veh_speed"][1], "m/s", "start_state.veh_speed"),
    "veh_speed_obs_max": (PHYSICAL_LIMITS["veh_speed"][1], "m/s", "start_state.veh_speed"),
    "ped_zone": (PHYSICAL_LIMITS["ped_x"][1], "m", "start_state.ped_x"),
    "time_limit": (MAX_TIME_LIMIT, "s", "MAX_TIME_LIMIT"),
}
"""Extent field -> (upper bound, unit, where it comes from). Why the start-state limits: an
extent whose approach a start state may not have (``--extent '{"approach_length": 1e9}'``
once trained with vehicles 8e8 m away while reset refused one at 101 m) is one set of
limits for both, so a start state at the extent's edge is always one reset accepts."""


@dataclass(frozen=True)
class ScenarioExtent:
    """Extent of one scenario, crossing frame, SI units (docs/design.md "Frame")."""

    approach_length: float = 30.0
    """m: the farthest upstream a vehicle starts (start states need 0 < veh_x <= this)."""
    approach_min: float = 10.0
    """m: the nearest upstream the embedded sampler starts a vehicle."""
    veh_speed_min: float = 4.0
    """m/s: the embedded sampler's slowest starting vehicle."""
    veh_speed_max: float = 13.0
    """m/s: the embedded sampler's fastest starting vehicle."""
    veh_speed_limit: float = 20.0
    """m/s: the fastest start state accepted (data KDE bound)."""
    veh_speed_obs_max: float = 15.0
    """m/s: top of the observed vehicle speed (veh_speed, veh_speed_est map to [0, 1] over 0..this)."""
    veh_x_obs_margin: float = 10.0
    """m: the observed vehicle position spans -margin .. approach_length + margin."""
    ped_zone: float = 20.0
    """m: the pedestrian zone |ped_x| <= this (start states, ped_x and ped_x_est observations)."""
    time_limit: float = 20.0
    """s: the episode length training truncates at; the observed time t spans 0..this."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or v == float("inf"):
                raise ValueError(f"ScenarioExtent.{f.name} must be a finite number > 0, got {v!r}")
            hi, unit, source = EXTENT_LIMITS[f.name]
            if v > hi:
                raise ValueError(f"ScenarioExtent.{f.name} = {v:g} {unit} is above {hi} {unit}, the "
                                 f"physical limit ({source}, PHYSICAL_LIMITS)")
        if self.approach_min > self.approach_length:
            raise ValueError(f"ScenarioExtent.approach_min={self.approach_min} must be <= "
                             f"approach_length={self.approach_length}")
        if not self.veh_speed_min <= self.veh_speed_max <= self.veh_speed_limit:
            raise ValueError(f"ScenarioExtent needs veh_speed_min <= veh_speed_max <= veh_speed_limit, "
                             f"got {self.veh_speed_min}, {self.veh_speed_max}, {self.veh_speed_limit}")

    @property
    def veh_x_obs(self) -> tuple[float, float]:
        """(low, high) m of the observed vehicle position (veh_x, veh_x_est)."""
        return (-self.veh_x_obs_margin, self.approach_length + self.veh_x_obs_margin)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "extent",
                  base: ScenarioExtent | None = None) -> ScenarioExtent:
        """From a mapping (config.json's ``sim.extent``, ``--extent``); missing fields come from
        ``base`` (default: the paper's extent); unknown or non-numeric fields are an error
        naming ``where`` and the field."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: expected a mapping of extent fields, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = set(d) - set(names)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {names}")
        kw: dict[str, float] = {}
        for k, v in d.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{where}: field {k!r} must be a number, got {v!r}")
            kw[k] = float(v)
        try:
            return dataclasses.replace(base or cls(), **kw)
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from e


DEFAULT_EXTENT = ScenarioExtent()

EXTENT_PRESETS: dict[str, ScenarioExtent] = {
    "default": DEFAULT_EXTENT,
    # The paper's Leeds traffic (issue 28): vehicles 30-115 m upstream at 11-15.5 m/s (40-56
    # km/h), observed up to 17 m/s, 25 s episodes. 115 m holds the experiments' farthest
    # starts (50 km/h x 8 s = 111 m, 35 mph x 7 s = 110 m) with a margin.
    "leeds": ScenarioExtent(approach_length=115.0, approach_min=30.0, veh_speed_min=11.0,
                            veh_speed_max=15.5, veh_speed_obs_max=17.0, time_limit=25.0),
}
"""Named extents (``--extent NAME`` in training and the crossing experiments)."""
