"""fitting/study."""
