"""A matplotlib figure saved atomically and closed: the one way every figure of the project
is written (issue 29 found five copies, each with its own dpi; the dpi stays the caller's).

Why atomic: a reader (a study report, a resumed run) never sees half a PNG; why closed
here: pyplot keeps every open figure alive, and a study draws hundreds.
"""

from __future__ import annotations

import os
from typing import Any

import matplotlib.pyplot as plt

from pedmujoco.tools.atomic import atomic_path


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int, **savefig: Any) -> None:
    """Write ``fig`` to ``path`` at ``dpi`` (format from the suffix), then close it, also
    when writing fails; ``savefig`` goes to ``Figure.savefig`` (``bbox_inches``, ...)."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, **savefig)
    finally:
        plt.close(fig)
