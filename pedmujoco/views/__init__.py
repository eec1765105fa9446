"""pedmujoco/views."""
