"""training/sac."""
