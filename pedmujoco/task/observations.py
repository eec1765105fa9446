"""Observation features and their normalisation tables (paper, "Observation space").

Each agent's observation is a vector of named features, scaled linearly from
[low, high] to [0, 1] and clipped there, so every observation lies in its Box.
The table depends on the variant: a feature exists only where its constraint is
on (e.g. Kalman variances only with visual noise, step time only with ballistic
steps, a non-policy parameter only if the variant uses it). The ranges of time, the
pedestrian's x and the vehicle's position and speed come from the scenario's extent
(``pedmujoco.world.extent``), so a vehicle starting 90 m away is seen, not clipped.

``python -m pedmujoco.observations`` prints every table.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pedmujoco.task.variants import VARIANTS, Variant
from pedmujoco.tools.numeric import ONE, ZERO, clip
from pedmujoco.world.extent import DEFAULT_EXTENT, ScenarioExtent


class Feature(NamedTuple):
    name: str
    low: float
    high: float
    unit: str


_PED_Y = Feature("ped_y", -12.0, 8.0, "m")
_HEADING = Feature("ped_heading", -math.pi, math.pi, "rad")
_C_TIME_PED = Feature("c_time_ped", 0.0, 1.5, "1/s")


def _time(e: ScenarioExtent) -> Feature:
    return Feature("t", 0.0, e.time_limit, "s")


def _ped_x(e: ScenarioExtent, name: str = "ped_x") -> Feature:
    return Feature(name, -e.ped_zone, e.ped_zone, "m")


def _veh_x(e: ScenarioExtent, name: str) -> Feature:
    return Feature(name, *e.veh_x_obs, "m")


def _veh_speed(e: ScenarioExtent, name: str) -> Feature:
    return Feature(name, 0.0, e.veh_speed_obs_max, "m/s")


def pedestrian_features(v: Variant, extent: ScenarioExtent = DEFAULT_EXTENT) -> list[Feature]:
    """Own x, y, speed, heading, (gaze); the vehicle's x and speed, (their variances);
    (step time left); own parameters; the vehicle population's (mu, sigma). ``extent``
    sets the ranges of t, ped_x, veh_x_est and veh_speed_est."""
    f = [
        _time(extent),
        _ped_x(extent),
        _PED_Y,
        Feature("ped_speed", 0.0, 2.5, "m/s"),
        _HEADING,
    ]
    if v.acuity:
        f.append(Feature("gaze", -math.pi / 2, math.pi / 2, "rad, relative to body"))
    f += [_veh_x(extent, "veh_x_est"), _veh_speed(extent, "veh_speed_est")]
    if v.noise:
        f += [
            Feature("veh_x_var", 0.0, 25.0, "m^2"),
            Feature("veh_speed_var", 0.0, 25.0, "(m/s)^2"),
        ]
    if v.ped_ballistic:
        f.append(Feature("step_time_left", 0.0, 2.0, "s"))
    if v.noise:
        f.append(Feature("nu_ped", 0.0, 0.15, "rad"))
    if v.ped_effort:
        f.append(Feature("w_ped", 0.0, 0.7, "-"))
    if v.noise:
        f += [Feature("mu_nu_veh", 0.0, 0.1, "rad"), Feature("sigma_nu_veh", 0.0, 0.01, "rad")]
    if v.veh_lowpass:
        f += [Feature("mu_w_veh", 0.0, 10.0, "-"), Feature("sigma_w_veh", 0.0, 1.0, "-")]
    # Opt-in parameters (issue 15), appended so the paper's variants' tables are unchanged.
    if v.time_cost:
        f += [_C_TIME_PED, Feature("mu_c_time_veh", 0.0, 1.0, "1/s"),
              Feature("sigma_c_time_veh", 0.0, 0.1, "1/s")]
    if v.veh_comfort:
        f += [Feature("mu_c_comfort_veh", 0.0, 0.5, "1/((m/s^2)^2 s)"),
              Feature("sigma_c_comfort_veh", 0.0, 0.05, "1/((m/s^2)^2 s)")]
    return f


def vehicle_features(v: Variant, extent: ScenarioExtent = DEFAULT_EXTENT) -> list[Feature]:
    """Own x, speed, acceleration, (target); the pedestrian's x, y, vx, vy, (variances),
    heading; own parameters; the pedestrian population's (mu, sigma). ``extent`` sets the
    ranges of t, veh_x, veh_speed and ped_x_est."""
    f = [
        _time(extent),
        _veh_x(extent, "veh_x"),
        _veh_speed(extent, "veh_speed"),
        Feature("veh_accel", -5.0, 3.0, "m/s^2"),
    ]
    if v.veh_lowpass:
        f.append(Feature("veh_target_accel", -5.0, 3.0, "m/s^2"))
    f += [
        _ped_x(extent, "ped_x_est"),
        Feature("ped_y_est", -12.0, 8.0, "m"),
        Feature("ped_vx_est", -2.5, 2.5, "m/s"),
        Feature("ped_vy_est", -2.5, 2.5, "m/s"),
    ]
    if v.noise:
        f += [
            Feature("ped_x_var", 0.0, 4.0, "m^2"),
            Feature("ped_y_var", 0.0, 4.0, "m^2"),
            Feature("ped_vx_var", 0.0, 4.0, "(m/s)^2"),
            Feature("ped_vy_var", 0.0, 4.0, "(m/s)^2"),
        ]
    f.append(_HEADING)
    if v.noise:
        f.append(Feature("nu_veh", 0.0, 0.15, "rad"))
    if v.veh_lowpass:
        f.append(Feature("w_veh", 0.0, 12.0, "-"))
    if v.noise:
        f += [Feature("mu_nu_ped", 0.0, 0.1, "rad"), Feature("sigma_nu_ped", 0.0, 0.01, "rad")]
    if v.ped_effort:
        f += [Feature("mu_w_ped", 0.0, 0.5, "-"), Feature("sigma_w_ped", 0.0, 0.05, "-")]
    # Opt-in parameters (issue 15), appended so the paper's variants' tables are unchanged.
    if v.time_cost:
        f += [Feature("c_time_veh", 0.0, 1.5, "1/s"), Feature("mu_c_time_ped", 0.0, 1.0, "1/s"),
              Feature("sigma_c_time_ped", 0.0, 0.1, "1/s")]
    if v.veh_comfort:
        f.append(Feature("c_comfort_veh", 0.0, 0.7, "1/((m/s^2)^2 s)"))
    return f


def context_slot_features(v: Variant, extent: ScenarioExtent, j: int) -> list[Feature]:
    """The driver's features of the ``j``-th nearest context pedestrian ahead in its lane
    (1-based): present (the mask), its x, y, vx, vy and, with noise, their variances, each with
    the range of the main pedestrian's same feature (x: the approach, where the lane ahead is)."""
    p = f"ctx{j}_"
    f = [Feature(p + "present", 0.0, 1.0, "1 = listed, 0 = padding"), _veh_x(extent, p + "x_est"),
         Feature(p + "y_est", -12.0, 8.0, "m"), Feature(p + "vx_est", -2.5, 2.5, "m/s"),
         Feature(p + "vy_est", -2.5, 2.5, "m/s")]
    if v.noise:
        f += [Feature(p + "x_var", 0.0, 4.0, "m^2"), Feature(p + "y_var", 0.0, 4.0, "m^2"),
              Feature(p + "vx_var", 0.0, 4.0, "(m/s)^2"), Feature(p + "vy_var", 0.0, 4.0, "(m/s)^2")]
    return f


def context_features(v: Variant, extent: ScenarioExtent, k: int) -> list[Feature]:
    """``k`` slots of ``context_slot_features``, nearest first, appended to the driver's table
    in runs with context (``SimConfig.context_k``); none for k = 0 (a run without context)."""
    return [f for j in range(1, k + 1) for f in context_slot_features(v, extent, j)]


class Normaliser:
    """Maps a dict of raw feature arrays (N,) to a (N, k) array in [0, 1]."""

    def __init__(self, features: list[Feature]) -> None:
        self.features = features
        self.names = [f.name for f in features]
        self.low = np.array([f.low for f in features])
        self.span = np.array([f.high - f.low for f in features])
        self._inv_span = 1.0 / self.span

    def __call__(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        # (k, N) from the list in one call: 2x faster than filling columns one by one at
        # N = 1, which the single-episode env pays every step. No in-place operations:
        # on tiny arrays numpy's ``out=`` costs more than a new array.
        x = (np.array([raw[name] for name in self.names], dtype=float).T - self.low) * self._inv_span
        return clip(x, ZERO, ONE)

    def denormalise(self, obs: np.ndarray) -> np.ndarray:
        return self.low + np.asarray(obs) * self.span

    def index(self, name: str) -> int:
        return self.names.index(name)


class ObservationPlan(NamedTuple):
    """Per raw row the affine map to [0, 1] (``x * scale + offset``), and each agent's rows."""

    scale: np.ndarray  # (rows, 1)
    offset: np.ndarray  # (rows, 1)
    ped_rows: np.ndarray  # indices into the raw rows, in ``ped_norm.names`` order
    veh_rows: np.ndarray


def observation_plan(raw_rows: tuple[str, ...], raw_sign: np.ndarray, ped_norm: Normaliser,
                     veh_norm: Normaliser) -> ObservationPlan:
    """The feature tables folded into one scaling of the simulator's raw matrix.

    Why a plan and not a dict per step: one matrix, one scaling and two gathers cost
    a third of building and normalising a dict of 38 arrays at N = 1. The result is
    the tables' ``Normaliser`` applied to the raw features (tested). ``raw_sign`` (rows,)
    is +-1 per row: the matrix holds a velocity where the feature is a speed.
    """
    table: dict[str, Feature] = {}
    for f in ped_norm.features + veh_norm.features:
        if table.setdefault(f.name, f) != f:
            raise ValueError(f"feature {f.name!r} is scaled differently for the two agents")
    scale, offset = np.zeros((len(raw_rows), 1)), np.zeros((len(raw_rows), 1))
    for r, name in enumerate(raw_rows):
        if name in table:  # rows no agent observes in this variant stay 0
            f = table[name]
            scale[r], offset[r] = raw_sign[r] / (f.high - f.low), -f.low / (f.high - f.low)
    return ObservationPlan(scale, offset, np.array([raw_rows.index(n) for n in ped_norm.names]),
                           np.array([raw_rows.index(n) for n in veh_norm.names]))


def format_tables() -> str:
    lines = []
    for v in VARIANTS.values():
        for agent, fn in (("pedestrian", pedestrian_features), ("vehicle", vehicle_features)):
            lines.append(f"## {v.name} / {agent}")
            lines.append(f"{'feature':<18}{'low':>9}{'high':>9}  unit")
            for f in fn(v):
                lines.append(f"{f.name:<18}{f.low:>9.3g}{f.high:>9.3g}  {f.unit}")
            lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_tables())
