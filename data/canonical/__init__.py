"""data/canonical."""
