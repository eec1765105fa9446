"""Which episodes' vehicles hit a context road user this step: a numpy broad phase, then
MuJoCo's narrow phase in the scene, and the rule of whose act a contact is.

Why apart from :class:`pedmujoco.sim.context.ContextBank`: the bank stores the replays and
the driver's percept of them; deciding a hit is the collision job (the broad phase's reach,
the scene's contacts, the standing-vehicle rule) and reads only positions.
docs/environment.md "Context road users", "Collision" and "Only a vehicle that drives into a
body hits it".
"""

from __future__ import annotations

import numpy as np

from pedmujoco.tools.numeric import any_true
from pedmujoco.world.geometry import AgentDims
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.state import VehState

_BROADPHASE_MARGIN = 0.05  # m: the reach below is already a bound no contact lies beyond
#: m/s: a vehicle slower than this stands. A replayed road user cannot react, so one that walks
#: into a standing car, or into the rear half of a creeping one (the logged car was elsewhere),
#: is no collision of the driver's: a hit is a moving vehicle's contact with a body ahead of its
#: centre, the half it drives into.
REST_SPEED_MPS = 0.1


def contact_reach(dims: AgentDims) -> np.ndarray:
    """(2, 2) m, per kind (ped, veh) and axis (x, y): the centre distance from the vehicle's
    beyond which no contact is possible (a context vehicle at any yaw: its half diagonal)."""
    half_diag = np.hypot(dims.veh_length, dims.veh_width) / 2
    return _BROADPHASE_MARGIN + np.array(
        [[dims.veh_length / 2 + dims.ped_radius, dims.veh_width / 2 + dims.ped_radius],
         [dims.veh_length / 2 + half_diag, dims.veh_width / 2 + half_diag]])


def vehicle_hits(scene: CrossingScene, veh: VehState, live: np.ndarray, steps: np.ndarray, kind: np.ndarray,
                 x: np.ndarray, y: np.ndarray, heading: np.ndarray, reach_x: np.ndarray,
                 reach_y: np.ndarray) -> np.ndarray:
    """(N,) bool: the vehicle of a ``live`` episode, moving, touches a context body ahead of its
    centre. ``kind``, ``x``, ``y`` (m; far away where a track is absent), ``reach_x``,
    ``reach_y``: (N, M), every track of every episode at this step; ``heading`` (N, T, M) rad
    over the episode, read at ``steps`` for the near bodies only."""
    out = np.zeros(len(live), dtype=bool)
    veh_x, veh_y = veh.x, veh.y
    live = live & (np.abs(veh.speed) >= REST_SPEED_MPS)
    near = (np.abs(x - veh_x[:, None]) < reach_x) & (np.abs(y - veh_y[:, None]) < reach_y)
    near &= x < veh_x[:, None]  # ahead: the vehicle drives towards -x
    if not any_true(near):  # the common case: every body metres from the vehicle
        return out
    for i in np.flatnonzero(near.any(axis=1) & live):
        cols = np.flatnonzero(near[i])
        hits = scene.context_contacts(float(veh_x[i]), float(veh_y[i]), kind[i, cols], x[i, cols], y[i, cols],
                                      heading[i, steps[i], cols])
        out[i] = bool(hits.any())
    return out
