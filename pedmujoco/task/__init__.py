"""pedmujoco/task."""
