"""pedmujoco/world."""
