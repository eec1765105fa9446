"""fitting/optimise."""
