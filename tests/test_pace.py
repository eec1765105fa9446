"""What pace a trained run chooses (fitting.measures.pace_probe) against its objective's optimum
(training.settings.optimal_pace), on the committed undiscounted VMC run (models/pace, issue 27)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fitting.measures.pace_probe import crossing_speeds, free_acceleration, free_walking_speed, population_at
from training.loader import load_run
from training.settings.optimal_pace import pedestrian_optimum

RUN = Path(__file__).resolve().parents[1] / "models" / "pace" / "VMC-undiscounted"


@pytest.fixture(scope="module")
def policy():  # type: ignore[no-untyped-def]
    return load_run(RUN)


def test_crossing_speed_is_path_over_time_on_the_road() -> None:
    """A pedestrian standing 1 s behind the kerb, then 2 m/s across: the speed on the road is
    2 m/s whatever it did before; one that never reaches the goal has none."""
    dt, kerb, goal = 0.1, -1.75, 1.75
    y = np.concatenate([np.full(11, -2.0), -2.0 + 0.2 * np.arange(1, 22)])  # 1.1 s still, then 2 m/s
    x = np.zeros_like(y)
    live = np.ones(len(y) - 1, dtype=bool)
    live[np.argmax(y[1:] >= goal) + 1:] = False  # left at the step it reached the goal
    got = crossing_speeds(np.stack([x, x]), np.stack([y, np.minimum(y, 1.0)]), np.stack([live, live]),
                          kerb, goal, dt)
    assert got[0] == pytest.approx(2.0, rel=0.05)
    assert np.isnan(got[1])


def test_the_undiscounted_run_walks_near_its_optimum_at_the_midpoint(policy) -> None:  # type: ignore[no-untyped-def]
    """With nothing to hurry it, the paper's midpoint w_ped (0.275): within 0.2 m/s of the
    undiscounted optimum for the lane (issue 27's must-hold, on this run)."""
    g = policy.sim_config.geometry
    best = pedestrian_optimum(0.275, g.lane_far_y - g.kerb_near_y, policy.config["settings"]["gamma"],
                              "undiscounted").best
    r = free_walking_speed(policy, population_at("w_ped", 0.275), n=60)
    assert abs(r.median - best) <= 0.2, (r.median, best)


def test_a_heavier_effort_weight_slows_the_walk(policy) -> None:  # type: ignore[no-untyped-def]
    low = free_walking_speed(policy, population_at("w_ped", 0.05), n=60).median
    high = free_walking_speed(policy, population_at("w_ped", 0.5), n=60).median
    assert low > high


def test_the_driver_accelerates_below_the_action_limit_through_its_low_pass(policy) -> None:  # type: ignore[no-untyped-def]
    """Nothing to yield to, from 1.5 m/s: the peak actual acceleration stays under the 3 m/s^2
    target limit (the low-pass only approaches a target, never passes it) and is positive."""
    r = free_acceleration(policy, population_at("w_veh", 5.5), n=30)
    assert 0.5 < r.median < policy.sim_config.veh_accel_max
