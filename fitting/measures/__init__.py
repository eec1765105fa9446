"""fitting/measures."""
