"""Gymnasium ids of the single-agent envs, registered when ``pedmujoco`` is imported.

Why here and not in :mod:`pedmujoco.envs.wrappers`: ``import pedmujoco`` stays cheap
(registration stores a string entry point; the wrapper, MuJoCo and the simulator
load only at ``gymnasium.make``), and ``gymnasium.make("pedmujoco/...")`` works
after a plain ``import pedmujoco``. Ids: ``pedmujoco/Pedestrian-<V>-v0`` and
``pedmujoco/Vehicle-<V>-v0`` for every variant ``V`` in ``pedmujoco.task.variants.VARIANTS``.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from pedmujoco.task.variants import VARIANTS

ENTRY_POINT = "pedmujoco.envs.wrappers:SingleAgentCrossingEnv"


def env_id(agent: str, variant: str) -> str:
    """``("pedestrian", "VMC")`` -> ``pedmujoco/Pedestrian-VMC-v0``."""
    return f"pedmujoco/{agent.capitalize()}-{variant}-v0"


def env_ids() -> list[str]:
    """Every registered id, pedestrian and vehicle, in variant order."""
    return [env_id(agent, v) for v in VARIANTS for agent in ("pedestrian", "vehicle")]


def register_all() -> None:
    """Register every id once (a second import or call changes nothing)."""
    for v in VARIANTS:
        for agent in ("pedestrian", "vehicle"):
            gid = env_id(agent, v)
            if gid not in registry:
                register(id=gid, entry_point=ENTRY_POINT, kwargs={"variant": v, "agent": agent})
