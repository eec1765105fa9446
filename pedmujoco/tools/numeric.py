"""Constants for the per-step arithmetic, as 0-d float64 arrays.

Why: under NumPy 2's scalar rules (NEP 50) an operation between an array and a
Python float first works out the float's "weak" type, which costs about as much
as the arithmetic itself on the 1-element arrays of a single-episode env
(``a * 2.0`` ~0.6 us, ``a * c`` with ``c = np.array(2.0)`` ~0.26 us). Every
value is the same float64 either way, so results are bit-identical; only the
hot paths (one call per simulation step) use these.
"""

from __future__ import annotations

import numpy as np


def const(x: float) -> np.ndarray:
    """A read-only 0-d float64 array holding ``x``."""
    a = np.array(float(x))
    a.flags.writeable = False
    return a


ZERO = const(0.0)
HALF = const(0.5)
ONE = const(1.0)
PI = const(np.pi)
TWO_PI = const(2.0 * np.pi)


def clip(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
    """``x`` limited to [lo, hi] (elementwise, broadcasting), as a new array.

    ``np.clip`` says the same, but its argument handling costs several times the
    arithmetic on the 1-element arrays of a single-episode env; this is the
    ``minimum(maximum(...))`` it reduces to, with a name."""
    return np.minimum(np.maximum(x, lo), hi)


def any_true(mask: np.ndarray) -> bool:
    """``mask.any()`` for a bool array, at a third of its fixed cost on small arrays."""
    return bool(np.count_nonzero(mask))
