"""pedmujoco/humans."""
