"""fitting/experiments."""
