"""data/extraction."""
