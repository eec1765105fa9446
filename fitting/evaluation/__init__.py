"""fitting/evaluation."""
