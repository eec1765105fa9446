"""training/bc."""
