"""pedmujoco/tools."""
