"""``BatchSim``'s checkpoint: everything that changes while stepping, by name, and its loader.

Why apart from the step: the checkpoint's layout (its version, the saved key of each array)
is a file format, changed on its own schedule and tested on its own (tests/test_sim_state.py);
the simulator's methods ``state_dict`` / ``load_state_dict`` call these. The sim is taken
duck-typed (``Any``): this module is imported by ``sim/batch.py``, so it cannot import it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pedmujoco.sim.perceive import Percept
from pedmujoco.tools.state_dict import get_arrays, set_arrays

SIM_STATE_VERSION = 2  # 2: the opt-in parameters' rows in ``episode``
"""Version of :meth:`BatchSim.state_dict`'s layout; bump it when the named arrays change."""
SIM_ARRAYS = {"t": "t", "ped_x": "ped.x", "ped_y": "ped.y", "ped_heading": "ped.heading", "gaze": "ped.gaze",
              "veh_x": "veh.x", "veh_y": "veh.y", "veh_speed": "veh.speed", "veh_accel": "veh.accel",
              "veh_target": "veh.target", "steps": "steps", "ped_done": "ped.done", "veh_done": "veh.done",
              "ended": "ended", "collided": "collided", "nonyield_given": "veh.nonyield_given",
              "veh_in_zone": "veh.in_zone", "noise_z": "noise_z", "episode": "episode"}
"""The checkpoint's key of each state array -> where it lives (the keys of before the records)."""


def sim_state(sim: Any) -> dict[str, object]:
    """Copies of the sim's changing state; a run with context adds its bank under "context"
    (a run without context saves exactly the keys of before)."""
    p = sim.percept
    out = {"version": SIM_STATE_VERSION, "n": sim.n, "variant": sim.variant.name,
           "arrays": get_arrays(sim, SIM_ARRAYS),
           "percept": {k: np.array(v, copy=True) for k, v in p._asdict().items()},
           "gait": sim.gait.state_dict(), "belief": sim.belief.state_dict()}
    if sim.context is not None:
        out["context"] = sim.context.state_dict()
    return out


def load_sim_state(sim: Any, state: dict[str, Any]) -> None:
    """Inverse of :func:`sim_state`; a state of another version, size or variant, or with
    context for a sim without (or the reverse), is refused."""
    if state.get("version") != SIM_STATE_VERSION:
        raise ValueError(f"BatchSim state version {state.get('version')!r}, this code reads "
                         f"{SIM_STATE_VERSION}")
    if state.get("n") != sim.n or state.get("variant") != sim.variant.name:
        raise ValueError(f"BatchSim state of {state.get('n')} {state.get('variant')} episodes, "
                         f"this sim has {sim.n} {sim.variant.name}")
    if ("context" in state) != (sim.context is not None):
        raise ValueError("BatchSim state and sim disagree on context (SimConfig.context_k)")
    set_arrays(sim, SIM_ARRAYS, state["arrays"], "BatchSim")
    sim.percept = Percept(**{k: np.array(v, dtype=float) for k, v in state["percept"].items()})
    sim.gait.load_state_dict(state["gait"])
    sim.belief.load_state_dict(state["belief"])
    if sim.context is not None:
        sim.context.load_state_dict(state["context"])
