"""training/settings."""
