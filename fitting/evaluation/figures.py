"""The paper's Results figures, from rollouts and the real data (matplotlib, Agg).

Each function takes what it plots and a path; it writes to a temporary file in the
same folder and renames it, so a crash never leaves half a PNG behind.

- :func:`distributions`: per model (rows) and feature (columns), real vs model
  histograms, with the KS statistic and the NLL in each panel (Fig. "Distribution").
- :func:`trajectories`: (vehicle distance to the crossing point, pedestrian lateral
  distance) plane, per pair and model, with the 3 s positions as dots (Fig.
  "Trajectory"): above the origin = the pedestrian crossed first.
- :func:`speed_profiles`: mean speed against distance to the crossing point with a
  95% CI, repeats averaged per pair first (Fig. "Speed_distance").
- :func:`histogram_panels`: one histogram per model, for the gaze direction (VC,
  VMC) and the driver's target acceleration (MC, VMC).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fitting.measures.features import States  # noqa: E402
from pedmujoco.tools.figures import save_figure

REAL_COLOUR = "black"
MODEL_COLOUR = "tab:purple"
DOT_TIME_S = 3.0  # s, the paper's marker time on trajectory plots

_UNITS = {
    "ped_speed": "m/s", "ped_accel": "m/s²", "veh_speed": "m/s", "veh_accel": "m/s²",
    "ped_angular_velocity": "rad/s", "ped_angular_accel": "rad/s²", "distance": "m",
    "ped_x": "m", "veh_x": "m", "ped_y": "m", "ped_heading": "rad", "pet": "s",
}


def _save(fig: plt.Figure, path: Path) -> None:
    save_figure(fig, path, dpi=110, bbox_inches="tight")


def _finite(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float).ravel()
    return a[np.isfinite(a)]


def _density(a: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """The histogram's density (zeros for no data, where ``np.histogram`` would give NaN)."""
    if not len(a):
        return np.zeros(len(bins) - 1)
    return np.histogram(a, bins=bins, density=True)[0]


def distributions(real: Mapping[str, np.ndarray], models: Mapping[str, Mapping[str, np.ndarray]],
                  scores: Mapping[str, Mapping[str, Mapping[str, float]]], features: Sequence[str],
                  path: Path) -> None:
    """``real[f]``, ``models[name][f]``: feature arrays; ``scores[name][f]`` = {"KS", "NLL"}."""
    names = list(models)
    fig, axes = plt.subplots(len(names), len(features), squeeze=False,
                             figsize=(2.8 * len(features), 2.2 * len(names)))
    for j, f in enumerate(features):
        r = _finite(real[f])
        lo, hi = np.percentile(r, [0.5, 99.5]) if len(r) else (0.0, 1.0)
        pad = 0.25 * (hi - lo) if hi > lo else 1.0
        bins = np.linspace(lo - pad, hi + pad, 40)
        for i, name in enumerate(names):
            ax = axes[i, j]
            m = np.clip(_finite(models[name][f]), bins[0], bins[-1])
            # one patch per histogram (stairs), not one per bar (hist): the figure has a panel
            # per model and feature, and drawing bars was most of a smoke study's evaluation
            ax.stairs(_density(np.clip(r, bins[0], bins[-1]), bins), bins, fill=True, color=REAL_COLOUR,
                      alpha=0.35, label="real")
            ax.stairs(_density(m, bins), bins, color=MODEL_COLOUR, lw=1.5, label=name)
            s = scores.get(name, {}).get(f, {})
            ax.text(0.97, 0.95, f"KS={s.get('KS', np.nan):.2f}\nNLL={s.get('NLL', np.nan):.2f}",
                    transform=ax.transAxes, ha="right", va="top", fontsize=7)
            if i == len(names) - 1:
                ax.set_xlabel(f"{f} ({_UNITS.get(f, '')})", fontsize=8)
            if j == 0:
                ax.set_ylabel(name, fontsize=9)
            ax.tick_params(labelsize=7)
    _save(fig, path)


def trajectories(real: States, model_states: Mapping[str, States], model_segment: Mapping[str, np.ndarray],
                 pair_rows: Sequence[int], labels: Sequence[str], path: Path) -> None:
    """Rows = chosen real pairs (``pair_rows`` into ``real``), columns = models. Each panel:
    x = vehicle distance to the crossing point (veh_x, m; upstream > 0, axis reversed so
    time runs left to right), y = pedestrian lateral distance (ped_y, m; > 0 = past the
    vehicle's path). Dots: positions at 3 s (purple model, black real)."""
    names = list(model_states)
    k3 = int(round(DOT_TIME_S / real.dt))
    fig, axes = plt.subplots(len(pair_rows), max(len(names), 1), squeeze=False,
                             figsize=(3.0 * max(len(names), 1), 2.6 * len(pair_rows)))
    for i, (row, label) in enumerate(zip(pair_rows, labels, strict=True)):
        n = int(real.length[row])
        for j, name in enumerate(names):
            ax = axes[i, j]
            s, seg = model_states[name], model_segment[name]
            for m in np.nonzero(seg == row)[0]:
                ax.plot(s.veh_x[m, :n], s.ped_y[m, :n], color=MODEL_COLOUR, lw=1, alpha=0.6)
                if k3 < n:
                    ax.plot(s.veh_x[m, k3], s.ped_y[m, k3], "o", color=MODEL_COLOUR, ms=4)
            ax.plot(real.veh_x[row, :n], real.ped_y[row, :n], color=REAL_COLOUR, lw=1.5)
            if k3 < n:
                ax.plot(real.veh_x[row, k3], real.ped_y[row, k3], "o", color=REAL_COLOUR, ms=4)
            ax.axhline(0, color="grey", lw=0.5)
            ax.axvline(0, color="grey", lw=0.5)
            if not ax.xaxis_inverted():
                ax.invert_xaxis()
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_title(name, fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{label}\nped y (m)", fontsize=8)
            if i == len(pair_rows) - 1:
                ax.set_xlabel("vehicle x to crossing (m)", fontsize=8)
    _save(fig, path)


def _binned_profile(dist: np.ndarray, speed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(M, B) mean speed of each trajectory in each distance bin (NaN if never there)."""
    m = dist.shape[0]
    out = np.full((m, len(edges) - 1), np.nan)
    b = np.digitize(dist, edges) - 1
    for r in range(m):
        ok = np.isfinite(dist[r]) & np.isfinite(speed[r]) & (b[r] >= 0) & (b[r] < len(edges) - 1)
        if ok.any():
            sums = np.bincount(b[r][ok], weights=speed[r][ok], minlength=len(edges) - 1)
            cnt = np.bincount(b[r][ok], minlength=len(edges) - 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[r] = np.where(cnt > 0, sums / cnt, np.nan)
    return out


def _per_pair(profile: np.ndarray, segment: np.ndarray, n_pairs: int) -> np.ndarray:
    """Average the repeats of each pair first (the paper's caption)."""
    out = np.full((n_pairs, profile.shape[1]), np.nan)
    for g in range(n_pairs):
        rows = profile[segment == g]
        if len(rows):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN bins stay NaN
                out[g] = np.nanmean(rows, axis=0)
    return out


def _mean_ci(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.sum(np.isfinite(p), axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # bins with < 2 pairs
        mean = np.nanmean(p, axis=0)
        sd = np.nanstd(p, axis=0, ddof=1)
    half = np.where(n > 1, 1.96 * sd / np.sqrt(np.maximum(n, 1)), np.nan)
    return mean, half


def speed_profiles(real: States, model_states: Mapping[str, States], model_segment: Mapping[str, np.ndarray],
                   path: Path) -> None:
    """Rows = models, columns = pedestrian / vehicle. Distance to the crossing point along
    each agent's approach: pedestrian -ped_y, vehicle veh_x (m, > 0 before it; axis
    reversed). Mean over pairs and 95% CI (1.96 standard errors)."""
    names = list(model_states)
    ped_edges = np.arange(-4.0, 8.01, 0.5)  # m
    veh_edges = np.arange(-6.0, 30.01, 1.0)  # m
    fig, axes = plt.subplots(max(len(names), 1), 2, squeeze=False, figsize=(8, 2.4 * max(len(names), 1)))
    n_pairs = real.shape[0]
    for k, (edges, dist_of, label) in enumerate((
            (ped_edges, lambda s: -s.ped_y, "pedestrian"),
            (veh_edges, lambda s: s.veh_x, "vehicle"))):
        centres = 0.5 * (edges[1:] + edges[:-1])
        speed_of = (lambda s: s.ped_speed) if k == 0 else (lambda s: s.veh_speed)
        real_p = _binned_profile(dist_of(real), speed_of(real), edges)
        rm, rh = _mean_ci(real_p)
        for i, name in enumerate(names):
            ax = axes[i, k]
            s = model_states[name]
            mp = _per_pair(_binned_profile(dist_of(s), speed_of(s), edges), model_segment[name], n_pairs)
            mm, mh = _mean_ci(mp)
            for mean, half, c, lab in ((rm, rh, REAL_COLOUR, "real"), (mm, mh, MODEL_COLOUR, name)):
                ax.plot(centres, mean, color=c, label=lab)
                ax.fill_between(centres, mean - half, mean + half, color=c, alpha=0.2, lw=0)
            if not ax.xaxis_inverted():
                ax.invert_xaxis()
            ax.set_ylabel(f"{label} speed (m/s)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.legend(fontsize=7, loc="best")
            if i == len(names) - 1:
                ax.set_xlabel(f"{label} distance to crossing point (m)", fontsize=8)
    _save(fig, path)


def histogram_panels(values: Mapping[str, np.ndarray], xlabel: str, bins: np.ndarray, path: Path) -> None:
    """One histogram per model (share of samples), e.g. gaze direction or target acceleration."""
    names = list(values)
    fig, axes = plt.subplots(1, max(len(names), 1), squeeze=False, figsize=(3.2 * max(len(names), 1), 2.6))
    for j, name in enumerate(names):
        ax = axes[0, j]
        v = _finite(values[name])
        w = np.full(len(v), 1.0 / max(len(v), 1))
        ax.hist(np.clip(v, bins[0], bins[-1]), bins=bins, weights=w, color=MODEL_COLOUR)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("share of samples", fontsize=8)
    _save(fig, path)
