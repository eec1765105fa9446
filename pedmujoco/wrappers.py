"""The old path of :mod:`pedmujoco.envs.wrappers`, kept because users write
``pedmujoco.wrappers.single_agent(...)`` (README, issue 29: user-facing paths keep working).

(rewrite_imports: keep -- this module is the old path on purpose.)"""

from pedmujoco.envs.wrappers import SingleAgentCrossingEnv, single_agent

__all__ = ["SingleAgentCrossingEnv", "single_agent"]
