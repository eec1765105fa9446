"""The run's tables and picture: progress.csv, eval.csv, reward_curve.png (each written atomically)."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt  # noqa: E402

from pedmujoco.tools.atomic import atomic_write_text  # noqa: E402
from pedmujoco.tools.figures import save_figure

PROGRESS_FIELDS = ("env_steps", "wall_s", "cpu_s", "episodes", "grad_steps", "ped_return", "veh_return",
                   "success_rate", "collision_rate", "ped_first", "veh_first", "window_episodes")
EVAL_FIELDS = ("env_steps", "wall_s", "cpu_s", "grad_steps", "success_rate", "collision_rate",
               "ped_goal_rate", "veh_goal_rate", "ped_return", "veh_return", "ped_first", "veh_first")
CONTEXT_FIELDS = ("context_collision_rate",)
"""The columns progress.csv and eval.csv add in runs with context (episodes ended by the vehicle
hitting a replayed road user); a run without context writes the columns of before."""


def with_context(fields_: Sequence[str], context: bool) -> tuple[str, ...]:
    return (*fields_, *CONTEXT_FIELDS) if context else tuple(fields_)


def write_csv(path: Path, fields_: Sequence[str], rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields_), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def plot_reward_curve(path: Path, rows: list[dict[str, Any]], eval_rows: list[dict[str, Any]],
                      title: str = "") -> None:
    """The paper's "Reward plot": mean episode return per agent against training steps,
    plus success and collision rates (training episodes and evaluations)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if rows:
        x = [r["env_steps"] for r in rows]
        ax1.plot(x, [r["ped_return"] for r in rows], ".-", label="pedestrian")
        ax1.plot(x, [r["veh_return"] for r in rows], ".-", label="vehicle")
        ax2.plot(x, [r["success_rate"] for r in rows], ".-", label="success (training episodes)")
        ax2.plot(x, [r["collision_rate"] for r in rows], ".-", label="collision (training episodes)")
    if eval_rows:
        ax2.plot([r["env_steps"] for r in eval_rows], [r["success_rate"] for r in eval_rows], "o-",
                 label="success (evaluation, deterministic)")
    ax1.set_ylabel("episode return")
    if ax1.get_legend_handles_labels()[0]:  # no rows yet: no legend (matplotlib would warn)
        ax1.legend()
    ax1.set_title(title)
    ax2.set_ylabel("rate")
    ax2.set_ylim(-0.02, 1.02)
    ax2.set_xlabel("joint environment steps")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
