"""SAC training of both agents (``python -m training.sac``) and the run loader (``training.loader``)."""
