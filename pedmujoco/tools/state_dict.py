"""Named-array state of the simulator's parts, for checkpoints: get and set by name, checked.

Why not pickle ``__dict__``: then the private attribute names are the file format, a
rename silently breaks every saved checkpoint, and a shape mismatch surfaces steps
later. Each stateful class lists the arrays that make up its state; loading checks the
names and shapes and says which one is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def get_arrays(obj: Any, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Copies of ``obj``'s arrays ``names`` (so the snapshot does not change with the object)."""
    return {n: np.array(getattr(obj, n), copy=True) for n in names}


def set_arrays(obj: Any, names: Sequence[str], state: Mapping[str, Any], where: str) -> None:
    """Set ``obj``'s arrays from ``state``; every name must be there, with the current shape."""
    missing = [n for n in names if n not in state]
    unknown = sorted(set(state) - set(names))
    if missing or unknown:
        raise ValueError(f"{where}: state has missing {missing} / unknown {unknown} arrays")
    for n in names:
        cur = getattr(obj, n)
        new = np.asarray(state[n])
        if new.shape != np.shape(cur):
            raise ValueError(f"{where}: array {n!r} has shape {new.shape}, expected {np.shape(cur)}")
        setattr(obj, n, new.astype(np.asarray(cur).dtype, copy=True))
