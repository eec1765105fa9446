"""The context settings of a training run (issue 31): their defaults, checks and saving rule.

Why apart from ``TrainConfig``: a run with context (``context_k > 0``) has rules of its own
(a data set to replay, a share in [0, 1]) and a run without context must save exactly the
settings it saved before the two existed (``CONTEXT_SETTINGS`` are then left out of
config.json, and a run saved without them loads with ``context_k`` 0).
"""

from __future__ import annotations

import math
import numbers

CONTEXT_SHARE = 0.5
"""``TrainConfig.context_share``'s default: as many episodes on the data's crowded road as on
the empty one (docs/training.md "Training with context")."""
CONTEXT_SETTINGS = ("context_k", "context_share", "context_obstacles")
"""The settings written to config.json only when ``context_k > 0``."""


def check_context(k: object, share: float, data: str, obstacles: float = 0.0) -> None:
    """``context_k`` an integer >= 0; ``context_share`` and ``context_obstacles`` in [0, 1] and
    left at their defaults without context (they would mean nothing); ``context_k > 0`` only
    with ``--data``."""
    if not (isinstance(obstacles, numbers.Real) and math.isfinite(obstacles) and 0.0 <= obstacles <= 1.0):
        raise ValueError(f"setting context_obstacles (--context-obstacles) must be in [0, 1], "
                         f"got {obstacles!r}")
    if obstacles and not k:
        raise ValueError("setting context_obstacles (--context-obstacles) needs context_k > 0 "
                         "(--context-k K): without context the driver cannot see the pedestrian put "
                         "in its lane")
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
        raise ValueError(f"setting context_k (--context-k) must be an integer >= 0, got {k!r}")
    if not (isinstance(share, numbers.Real) and math.isfinite(share) and 0.0 <= share <= 1.0):
        raise ValueError(f"setting context_share (--context-share) must be in [0, 1], got {share!r}")
    if not k and share != CONTEXT_SHARE:
        raise ValueError("setting context_share (--context-share) needs context_k > 0 (--context-k K): "
                         "without context no episode replays a segment's context")
    if k and not data:
        raise ValueError("setting context_k (--context-k) > 0 needs --data, a data set with context "
                         "tracks (format v2), whose segments' context the episodes replay")
