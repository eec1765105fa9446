"""pedmujoco/sim."""
