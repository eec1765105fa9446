"""The crossing experiments' figures: curves per speed and model (its right of way), 95 %
Wilson bands, written atomically (``fitting.evaluation.figures._save``: a crash leaves no half PNG)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fitting.evaluation.figures import _save  # noqa: E402

_STYLES = ("-", "--", ":", "-.")


def _series(rows: list[dict[str, Any]], key: str, sub: str, x: str) -> tuple[np.ndarray, ...]:
    xs = np.array([r[x] for r in rows], dtype=float)
    if sub == "share":
        y = np.array([np.nan if r[key]["p"] is None else r[key]["p"] for r in rows], dtype=float)
        lo = np.array([np.nan if r[key]["ci95"][0] is None else r[key]["ci95"][0] for r in rows], dtype=float)
        hi = np.array([np.nan if r[key]["ci95"][1] is None else r[key]["ci95"][1] for r in rows], dtype=float)
        return xs, y, lo, hi
    y = np.array([np.nan if r[key]["median"] is None else r[key]["median"] for r in rows], dtype=float)
    lo = np.array([np.nan if r[key]["q25"] is None else r[key]["q25"] for r in rows], dtype=float)
    hi = np.array([np.nan if r[key]["q75"] is None else r[key]["q75"] for r in rows], dtype=float)
    return xs, y, lo, hi


def _label(name: str, table: Mapping[str, Any]) -> str:
    return f"{name} ({table['variant']}, {table['right_of_way']})"


def _finish(fig: Any, axes: Any, panels: tuple[tuple[str, str, str], ...], xlabel: str, path: Path) -> None:
    """Titles, grids, the shares' axes on [0, 1] (a share panel's kind is "share"), one
    legend, and the atomic save: what every experiment figure ends with."""
    for ax, (_, kind, title) in zip(axes, panels, strict=True):
        ax.set_xlabel(xlabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        if kind == "share":
            ax.set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=7)
    _save(fig, path)


def gap_acceptance_figure(tables: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    """P(crosses before the vehicle), onset (median, quartiles) and collisions against the gap;
    a colour per speed, a line style per model."""
    panels = (("ped_first", "share", "P(pedestrian crosses first)"),
              ("onset_s", "quart", "crossing onset (s), first crossers"),
              ("collision", "share", "P(collision)"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = plt.get_cmap("viridis")
    for m, (name, table) in enumerate(tables.items()):
        speeds = sorted({r["speed_mph"] for r in table["rows"]})
        for s_i, mph in enumerate(speeds):
            rows = [r for r in table["rows"] if r["speed_mph"] == mph]
            colour = colours(s_i / max(len(speeds) - 1, 1) * 0.85)
            for ax, (key, kind, _) in zip(axes, panels, strict=True):
                x, y, lo, hi = _series(rows, key, kind, "gap_s")
                ax.plot(x, y, _STYLES[m % len(_STYLES)], color=colour, marker="o", ms=3,
                        label=f"{mph:.0f} mph, {_label(name, table)}")
                ax.fill_between(x, lo, hi, color=colour, alpha=0.12)
    _finish(fig, axes, panels, "gap at the start (s)", path)


def encounter_figure(tables: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    """P(pedestrian first), yield rate, minimum TTC and PET against the time to arrival;
    a line per model."""
    panels = (("ped_first", "share", "P(pedestrian first)"), ("yield", "share", "yield rate"),
              ("min_ttc_s", "quart", "minimum TTC (s)"), ("pet_s", "quart", "PET (s), > 0 pedestrian first"))
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    for m, (name, table) in enumerate(tables.items()):
        colour = plt.get_cmap("tab10")(m % 10)
        for ax, (key, kind, _) in zip(axes, panels, strict=True):
            x, y, lo, hi = _series(table["rows"], key, kind, "tta_s")
            ax.plot(x, y, _STYLES[m % len(_STYLES)], color=colour, marker="o", ms=3,
                    label=_label(name, table))
            ax.fill_between(x, lo, hi, color=colour, alpha=0.15)
    _finish(fig, axes, panels, "time to arrival at the start (s)", path)


FIGURES: dict[str, Callable[[Mapping[str, Mapping[str, Any]], Path], None]] = {
    "gap-acceptance": gap_acceptance_figure, "encounter": encounter_figure}
