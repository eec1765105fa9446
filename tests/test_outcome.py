"""Events -> reward terms -> termination, as pure functions on hand-placed states."""

from __future__ import annotations

import numpy as np

from pedmujoco.task.outcome import detect_events, reward_terms, terminate
from pedmujoco.task.rewards import RewardConfig
from pedmujoco.world.geometry import AgentDims, SiteGeometry
from pedmujoco.world.state import Live, PedState, VehState

G, D = SiteGeometry(), AgentDims()
T, F = np.array([True]), np.array([False])
LIVE = Live(T, T, T)


def _agents(ped_x=0.0, ped_y=-2.0, veh_x=30.0, in_zone=F, given=F, ped_done=F, veh_done=F):  # type: ignore[no-untyped-def]
    a = np.array
    ped = PedState(a([ped_x]), a([ped_y]), a([0.0]), a([0.0]), ped_done)
    veh = VehState(a([veh_x]), a([0.0]), a([10.0]), a([0.0]), a([0.0]), veh_done, in_zone, given)
    return ped, veh


def _events(ped_x=0.0, ped_y=-2.0, veh_x=30.0, collided=F, in_zone=F, given=F, ped_done=F):  # type: ignore[no-untyped-def]
    ped, veh = _agents(ped_x, ped_y, veh_x, in_zone, given, ped_done)
    return detect_events(G, D, ped, veh, collided, LIVE)


def test_the_nonyield_penalty_is_given_once_when_the_vehicle_enters_with_a_pedestrian_near() -> None:
    x_in = G.crossing_width / 2 + 4.0 + D.veh_length / 2  # the front 4 m before the zebra: in the 5 m zone
    first = _events(veh_x=x_in)
    assert first.nonyield[0] and first.veh_in_zone[0] and first.nonyield_given[0]
    again = _events(veh_x=x_in - 1.0, in_zone=first.veh_in_zone, given=first.nonyield_given)
    assert not again.nonyield[0] and again.nonyield_given[0]
    nobody = _events(ped_x=15.0, veh_x=x_in)  # pedestrian far along the road: nobody to yield to
    assert not nobody.nonyield[0]


def test_arrival_needs_the_goal_and_no_collision_and_the_terms_are_pure() -> None:
    at_goal = _events(ped_y=G.lane_far_y + 0.1)
    assert at_goal.ped_arrived[0]
    assert not _events(ped_y=G.lane_far_y + 0.1, collided=T).ped_arrived[0]
    cfg = RewardConfig()
    t = np.array([4.0])
    ped, veh = reward_terms(cfg, t, at_goal, np.array([0.1]), np.array([0.0]), LIVE)
    assert ped["arrive"][0] == cfg.arrive_base - cfg.arrive_time_cost * 4.0 and ped["move"][0] == 0.1
    assert veh["arrive"][0] == 0.0 and veh["collision"][0] == 0.0
    assert not at_goal.collided[0]  # the inputs are not changed by computing rewards


def test_collision_ends_and_the_time_limit_truncates() -> None:
    steps = np.array([5])
    end = terminate(_events(collided=T), LIVE, *_agents(), steps, 200, F, F)
    assert end.ended_now[0] and end.collided[0] and not end.truncated[0]
    assert end.ped_left_now[0] and end.veh_left_now[0]  # both leave when the episode ends
    timed = terminate(_events(), LIVE, *_agents(), np.array([200]), 200, F, F)
    assert timed.truncated[0] and timed.ended[0]
    running = terminate(_events(), LIVE, *_agents(), steps, 200, F, F)
    assert not running.ended_now[0] and not running.ped_done[0]
