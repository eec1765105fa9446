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

Names = Sequence[str] | Mapping[str, str]
"""The arrays of a state: names (each an attribute of the object), or key -> dotted attribute
path (``{"ped_x": "ped.x"}``), so that the saved keys need not be the attributes' names."""


def _paths(names: Names) -> list[tuple[str, str]]:
    return list(names.items()) if isinstance(names, Mapping) else [(n, n) for n in names]


def _owner(obj: Any, path: str) -> tuple[Any, str]:
    """The object holding the last attribute of ``path``, and that attribute's name."""
    *head, last = path.split(".")
    for part in head:
        obj = getattr(obj, part)
    return obj, last


def get_arrays(obj: Any, names: Names) -> dict[str, np.ndarray]:
    """Copies of ``obj``'s arrays ``names`` (so the snapshot does not change with the object)."""
    return {k: np.array(getattr(*_owner(obj, p)), copy=True) for k, p in _paths(names)}


def set_arrays(obj: Any, names: Names, state: Mapping[str, Any], where: str) -> None:
    """Set ``obj``'s arrays from ``state``; every name must be there, with the current shape."""
    paths = _paths(names)
    keys = [k for k, _ in paths]
    missing = [k for k in keys if k not in state]
    unknown = sorted(set(state) - set(keys))
    if missing or unknown:
        raise ValueError(f"{where}: state has missing {missing} / unknown {unknown} arrays")
    for k, p in paths:
        owner, attr = _owner(obj, p)
        cur = getattr(owner, attr)
        new = np.asarray(state[k])
        if new.shape != np.shape(cur):
            raise ValueError(f"{where}: array {k!r} has shape {new.shape}, expected {np.shape(cur)}")
        setattr(owner, attr, new.astype(np.asarray(cur).dtype, copy=True))
