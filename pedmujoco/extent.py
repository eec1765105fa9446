"""The scenario's extent: how far upstream and how fast the vehicle starts, the pedestrian
zone and the time limit (docs/environment.md "Scenario extent").

Why one object: the start-state bounds of the data KDE (``data.kde.PhysicalBounds``), the
embedded sampler's ranges (``pedmujoco.start_states``), the observation normalisation of the
distance, speed and time features (``pedmujoco.observations``) and the training time limit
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
