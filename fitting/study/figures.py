"""The study's own figures (the rest are ``fitting.evaluate``'s):

- ``reward_curves``: the paper's reward figure, every variant's training return in one plot;
- ``site_and_gaze``: one real pair and each model's rollout of it drawn over the site's
  background image (DUT clips have one), and the pedestrian's gaze direction as arrows
  along its path for the variants with gaze (the paper's gaze figure).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from data.plot import dut_background  # noqa: E402
from fitting.evaluation.report import representative_rows  # noqa: E402
from fitting.measures.features import states_from_pairs  # noqa: E402
from fitting.measures.outcomes import classify_outcomes  # noqa: E402
from pedmujoco.task.variants import VARIANTS  # noqa: E402
from pedmujoco.tools.figures import save_figure  # noqa: E402

_ARROW_EVERY = 5  # control steps between two gaze arrows (0.5 s at dt = 0.1 s)
_ARROW_M = 0.8  # m, drawn length of a gaze arrow


def _save(fig: Any, path: Path) -> None:
    save_figure(fig, path, dpi=90)


def representative_row(doc: Mapping[str, Any], segs: Sequence[Any]) -> int:
    """The first pair of the first real outcome class in rule order (the evaluator's
    choice for its trajectory figure)."""
    classes = classify_outcomes(states_from_pairs(segs))
    return representative_rows(classes)[0][0]


def reward_curves(runs: Mapping[str, Sequence[Path]], path: Path) -> None:
    """Mean training-episode return per agent against joint steps, one colour per
    variant, one line per seed (``progress.csv`` of every training run)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for k, (variant, files) in enumerate(runs.items()):
        for j, f in enumerate(files):
            with open(f, newline="") as fh:
                rows = list(csv.DictReader(fh))
            if not rows:
                continue
            x = [float(r["env_steps"]) for r in rows]
            for ax, key in zip(axes, ("ped_return", "veh_return"), strict=True):
                ax.plot(x, [float(r[key]) for r in rows], color=f"C{k}", lw=1.2, alpha=0.8,
                        label=variant if j == 0 else None)
    for ax, who in zip(axes, ("pedestrian", "vehicle"), strict=True):
        ax.set_title(f"{who} reward")
        ax.set_xlabel("joint environment steps")
        ax.set_ylabel("mean episode return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def _gaze_world(r: Any) -> np.ndarray:
    """Gaze direction in the frame (rad from +y, > 0 towards +x) along repeat 0."""
    return np.asarray(r.states.ped_heading[0] + r.gaze[0])


def site_and_gaze(pair: Any, rolls: Mapping[str, Any], out: Path, dut_root: str | None) -> list[str]:
    """Write ``site_trajectories.png`` (when the pair's site has a background image) and
    ``gaze_arrows.png`` (when a model has gaze); returns the file names written."""
    written = []
    if getattr(pair, "source", "") == "dut":
        bg = dut_background(pair, dut_root)
        if bg is not None:
            im, to_px = bg
            fig, ax = plt.subplots(figsize=(8, 6))
            ax.imshow(im)
            for who, xs, ys, style in (("real", pair.ped_x, pair.ped_y, "w-"),):
                px, py = to_px(np.asarray(xs), np.asarray(ys))
                ax.plot(px, py, style, lw=2.5, label=f"{who} pedestrian")
            vx, vy = to_px(np.asarray(pair.veh_x), np.asarray(pair.veh_y))
            ax.plot(vx, vy, "w--", lw=2.5, label="real vehicle")
            for k, (name, r) in enumerate(rolls.items()):
                st = r.states
                ok = np.isfinite(st.ped_x[0])
                px, py = to_px(st.ped_x[0][ok], st.ped_y[0][ok])
                ax.plot(px, py, "-", color=f"C{k}", lw=1.5, label=f"{name} pedestrian")
                vx, vy = to_px(st.veh_x[0][ok], st.veh_y[0][ok])
                ax.plot(vx, vy, "--", color=f"C{k}", lw=1.5)
            ax.set_xlim(0, im.shape[1])
            ax.set_ylim(im.shape[0], 0)
            ax.set_axis_off()
            ax.legend(loc="lower left", fontsize=7)
            ax.set_title(f"pair {pair.pair_id} over the site (one rollout per model; dashed: vehicle)",
                         fontsize=9)
            _save(fig, out / "site_trajectories.png")
            written.append("site_trajectories.png")
    gaze = {n: r for n, r in rolls.items() if r.variant in VARIANTS and VARIANTS[r.variant].acuity}
    if gaze:
        fig, axes = plt.subplots(1, len(gaze), figsize=(5.5 * len(gaze), 5), squeeze=False)
        for ax, (name, r) in zip(axes[0], gaze.items(), strict=True):
            st = r.states
            ok = np.isfinite(st.ped_x[0]) & r.ped_live[0]
            x, y = st.ped_x[0][ok], st.ped_y[0][ok]
            a = _gaze_world(r)[ok]
            ax.plot(x, y, "b-", lw=1.5, label="pedestrian path")
            vok = np.isfinite(st.veh_x[0])
            ax.plot(st.veh_x[0][vok], st.veh_y[0][vok], "r-", lw=1.5, label="vehicle path")
            sl = slice(None, None, _ARROW_EVERY)
            ax.quiver(x[sl], y[sl], np.sin(a[sl]), np.cos(a[sl]), angles="xy", scale_units="xy",
                      scale=1.0 / _ARROW_M, width=0.004, color="k", label="gaze direction")
            ax.plot(0, 0, "k+", ms=10)
            xs = np.r_[x, st.veh_x[0][vok], 0.0]
            ys = np.r_[y, 0.0]
            ax.set_xlim(xs.min() - 1.5, xs.max() + 1.5)
            ax.set_ylim(ys.min() - 1.5, ys.max() + 1.5)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m, along the road)")
            ax.set_ylabel("y (m, across)")
            ax.set_title(f"{name}: gaze along the path of pair {pair.pair_id}", fontsize=9)
            ax.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        _save(fig, out / "gaze_arrows.png")
        written.append("gaze_arrows.png")
    return written
