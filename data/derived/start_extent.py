"""A data set's scenario extent: derived from its start states, or checked against a given one.

Why in the data layer: training derives a run's extent from its ``--data`` set, and
evaluation and fitting check a run's saved extent against the set they are handed; both
must count the same start states (every 2 s segment start, ``start_states``) the same way, so that the
training error and the evaluation warning say the same numbers (docs/data-format.md
"Scenario extent").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from data.canonical.load import InteractionSet
from data.derived.kde import PhysicalBounds, describe_outside
from data.derived.splits import segments
from pedmujoco.world.extent import DEFAULT_EXTENT, EXTENT_LIMITS, ScenarioExtent
from pedmujoco.world.start_states import StartState

MARGIN = 0.10
"""Fraction added above the data's largest veh_x, veh_speed, |ped_x| and time to arrival."""
MIN_ARRIVAL_SPEED = 1.0  # m/s: slower vehicles (stopped, queuing) do not set the time limit
ARRIVAL_FACTOR = 1.5  # an episode lasts at least 1.5 x the slowest arrival at the start speed
# (room to slow down for a pedestrian and still pass): DUT and CQUT keep the paper's 20 s

#: The start-state features the extent bounds (the others are physical: action ranges, sides).
EXTENT_FEATURES = ("veh_x", "veh_speed", "ped_x")


SEGMENT_S = 2.0
"""s: the fitting segments' length (fitting.fit --segment's default); training starts episodes
from every segment start of the data, with the clock at 0 as fitting does."""


def start_states(s: InteractionSet) -> list[StartState]:
    """Every ``SEGMENT_S`` segment start of every pair (t = 0, 2 s, 4 s, ...): the states
    training fits its KDE to and derives or checks its extent on. Why one function: training
    counted these and evaluation each pair's first sample, so the same data were "17 of 18
    start states" outside the extent in training's error and "6 of 6" in evaluation's warning."""
    return [g.start_state() for g in segments(s, SEGMENT_S)]


def extent_from_states(states: Sequence[StartState], base: ScenarioExtent = DEFAULT_EXTENT,
                       margin: float = MARGIN) -> ScenarioExtent:
    """``base`` grown to hold ``states`` with ``margin``: approach_length >= (1 + margin) x the
    largest veh_x, veh_speed_limit and veh_speed_obs_max >= (1 + margin) x the fastest start,
    ped_zone >= (1 + margin) x the largest |ped_x|, time_limit >= ARRIVAL_FACTOR x (1 + margin)
    x the longest time to reach the crossing at the start speed (vehicles >= 1 m/s). Never
    smaller than ``base``, so data inside the paper's extent train in the paper's setting;
    the embedded sampler's ranges stay ``base``'s (a data set's runs do not use them)."""
    if not states:
        raise ValueError("extent from data: no start states")
    k = 1.0 + margin
    veh_x = _within_limit(states, "veh_x", lambda s: s.veh_x, "approach_length")
    veh_speed = _within_limit(states, "veh_speed", lambda s: s.veh_speed, "veh_speed_limit")
    ped_x = _within_limit(states, "ped_x", lambda s: abs(s.ped_x), "ped_zone")
    arrivals = [s.veh_x / s.veh_speed for s in states if s.veh_speed >= MIN_ARRIVAL_SPEED and s.veh_x > 0]
    arrival = max(arrivals, default=0.0)
    return dataclasses.replace(
        base,
        approach_length=max(base.approach_length, _grown(k * veh_x, "approach_length")),
        veh_speed_limit=max(base.veh_speed_limit, _grown(k * veh_speed, "veh_speed_limit")),
        veh_speed_obs_max=max(base.veh_speed_obs_max, _grown(k * veh_speed, "veh_speed_obs_max")),
        ped_zone=max(base.ped_zone, _grown(k * ped_x, "ped_zone")),
        time_limit=max(base.time_limit, _grown(ARRIVAL_FACTOR * k * arrival, "time_limit")),
    )


def _within_limit(states: Sequence[StartState], feature: str, value: Callable[[StartState], float],
                  field: str) -> float:
    """The largest ``value`` of ``states``; one beyond the extent field's physical limit (the
    start-state limit, ``pedmujoco.world.extent.EXTENT_LIMITS``) is a ValueError naming the feature:
    no extent can hold it, and reset would refuse such a start."""
    hi, unit, _ = EXTENT_LIMITS[field]
    values = [value(s) for s in states]
    beyond = [v for v in values if v > hi]
    if beyond:
        raise ValueError(f"extent from data: {feature} up to {max(beyond)} {unit} in {len(beyond)} of "
                         f"{len(values)} start states, beyond the physical limit {hi} {unit} "
                         "(PHYSICAL_LIMITS); such a start state is a unit slip or not of this site")
    return max(values)


def _grown(x: float, field: str) -> float:
    """``x`` rounded up, the margin cut at the field's physical limit (data at 115 m give a 120 m
    approach, not 126.5 m, which no start state may have)."""
    return min(_up(x), EXTENT_LIMITS[field][0])


def _up(x: float) -> float:
    """Rounded up to 0.1 (a readable config.json; never below ``x``)."""
    return math.ceil(x * 10.0 - 1e-9) / 10.0


def outside_extent(states: Sequence[StartState], extent: ScenarioExtent) -> dict[str, int]:
    """Per extent feature, how many ``states`` lie outside ``extent`` (features with none omitted)."""
    counts = PhysicalBounds.from_extent(extent).outside(states)
    return {k: v for k, v in counts.items() if k in EXTENT_FEATURES}


def outside_physical(states: Sequence[StartState], extent: ScenarioExtent) -> dict[str, int]:
    """Per other feature (action ranges, side of the road), how many ``states`` the KDE never samples."""
    counts = PhysicalBounds.from_extent(extent).outside(states)
    return {k: v for k, v in counts.items() if k not in EXTENT_FEATURES}


def describe(counts: dict[str, int], n: int, extent: ScenarioExtent) -> str:
    """'3 of 60 start states have veh_x outside [0, 30]; ...'."""
    return describe_outside(counts, n, PhysicalBounds.from_extent(extent))


def extent_warning(s: InteractionSet, extent: ScenarioExtent, who: str) -> str | None:
    """The warning for evaluating or fitting ``who`` (a run trained in ``extent``) on ``s``:
    the same numbers as training's error, or None when every start state is inside."""
    states = start_states(s)
    counts = outside_extent(states, extent)
    if not counts:
        return None
    return (f"warning: {who} was trained in a scenario extent its data lie outside of: "
            f"{describe(counts, len(states), extent)}; the run never saw such start states")
