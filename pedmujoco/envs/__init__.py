"""pedmujoco/envs."""
