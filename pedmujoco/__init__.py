"""pedmujoco: pedestrian and driver at a zebra crossing, two RL agents under human constraints.

Names are imported lazily so that ``python -m pedmujoco.<module>`` runs each module
once (no runpy double-import warning) and importing the package stays cheap.
Importing the package registers the single-agent Gymnasium ids
(``pedmujoco/Pedestrian-VMC-v0``, ...; :mod:`pedmujoco.envs.registration`).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "CrossingEnv": "pedmujoco.envs.env",
    "SiteGeometry": "pedmujoco.world.geometry",
    "Population": "pedmujoco.humans.params",
    "SimConfig": "pedmujoco.sim.config",
    "EmbeddedStartSampler": "pedmujoco.world.start_states",
    "StartState": "pedmujoco.world.start_states",
    "VARIANTS": "pedmujoco.task.variants",
    "Variant": "pedmujoco.task.variants",
    "get_variant": "pedmujoco.task.variants",
    "single_agent": "pedmujoco.envs.wrappers",
}

__all__ = list(_EXPORTS)

# The GL choice first: mujoco reads MUJOCO_GL once, at its import (pedmujoco.views.gl).
import pedmujoco.views.gl  # noqa: E402, F401
from pedmujoco.envs.registration import register_all as _register_all  # noqa: E402

_register_all()


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'pedmujoco' has no attribute {name!r}")
