"""data/derived."""
