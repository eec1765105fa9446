"""Draw one pair so anyone can check the frame alignment by eye (paper, Fig. 1).

``python -m data.plot PATH.csv --pair ID --out FIG.png [--root DUT]``

Right panel: the pair in the crossing frame with its site (lane, kerbs, zebra);
the vehicle must come from +x, the pedestrian go towards +y. Left panel (DUT pairs,
when the DUT folder is found): the same samples mapped back onto the clip's
background image, which shows whether the annotated geometry and offsets fit.
A pair with context (format v2) also shows the other road users of its clip over its
time span in both panels: thin paths, a square where each is at its first sample.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import matplotlib
import numpy as np

from data.canonical.load import Pair, load_set
from data.readers import dut_frame, dut_read
from pedmujoco.tools.destinations import check_writable

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

PixelMap = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
_CONTEXT_STYLE = {"ped": ("darkgreen", "context pedestrians"), "veh": ("darkorange", "context vehicles")}


def _identity(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return x, y


def _context(ax, p: Pair, to_xy: PixelMap = _identity) -> None:  # type: ignore[no-untyped-def]
    """The pair's context tracks (if any), each a thin path with a square at its first sample;
    the legend counts the tracks of each kind."""
    c = p.context
    if c is None:
        return
    labelled: set[str] = set()
    for kind, _, rows in c.tracks():
        colour, label = _CONTEXT_STYLE[kind]
        x, y = to_xy(c.x[rows], c.y[rows])
        ax.plot(x, y, "-", color=colour, lw=0.7, alpha=0.6, zorder=2,
                label=None if kind in labelled else f"{label} ({c.of_kind(kind).n_tracks})")
        ax.plot(x[:1], y[:1], "s", color=colour, ms=3, alpha=0.8, zorder=2)
        labelled.add(kind)


def _frame_panel(ax, p: Pair) -> None:  # type: ignore[no-untyped-def]
    s = p.site
    xmax = max(12.0, float(np.max(np.abs(np.r_[p.veh_x, p.ped_x]))) + 2)
    ax.axhspan(s.kerb_near_y, s.kerb_far_y, color="0.75", zorder=0)
    ax.axhspan(-s.lane_width / 2, s.lane_width / 2, color="0.6", zorder=0, label="vehicle lane")
    ax.add_patch(
        Rectangle(
            (-s.crossing_width / 2, s.kerb_near_y), s.crossing_width, s.kerb_far_y - s.kerb_near_y,
            facecolor="white", alpha=0.5, hatch="||", edgecolor="0.9", zorder=1, label="zebra",
        )
    )
    for y in (s.kerb_near_y, s.kerb_far_y):
        ax.axhline(y, color="k", lw=1)
    _context(ax, p)
    ax.plot(p.veh_x, p.veh_y, "r-", lw=2, label="vehicle")
    ax.plot(p.ped_x, p.ped_y, "b-", lw=2, label="pedestrian")
    step = max(1, int(round(1.0 / p.dt)))
    ax.plot(p.veh_x[::step], p.veh_y[::step], "r.", ms=6)
    ax.plot(p.ped_x[::step], p.ped_y[::step], "b.", ms=6)
    ax.plot(p.veh_x[0], p.veh_y[0], "ro", ms=9, mfc="none")
    ax.plot(p.ped_x[0], p.ped_y[0], "bo", ms=9, mfc="none")
    ax.plot(0, 0, "k+", ms=12)
    ax.set_xlim(-xmax, xmax)  # +x to the right: the vehicle comes from the right (Fig. 1)
    ax.set_ylim(s.kerb_near_y - 5, s.kerb_far_y + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, along the road)")
    ax.set_ylabel("y (m, across)")
    ax.set_title(f"{p.pair_id}: crossing frame (dots every 1 s, circles = start)", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)


class _ClipView(NamedTuple):
    site: dut_frame.DutSite
    clip: int
    off: tuple[float, float]  # m, the offset the extraction used
    ratio: float  # pixels per metre
    image: np.ndarray
    to_px: PixelMap


def _clip_view(p: Pair, root: str | None) -> _ClipView | None:
    try:
        r = dut_read.resolve_root(root)
    except FileNotFoundError:
        return None
    site = dut_frame.load_site()
    clip = int(str(p.meta["clip"]).removeprefix("dut"))
    fmap = dut_frame.frame_from_meta(site, p.meta)
    # the offset the extraction used: estimated (recorded in the pair) or annotated
    est = p.meta.get("offset_estimated_m")
    off = (float(est[0]), float(est[1])) if est is not None else site.offsets[clip]
    ratio = dut_read.ratio(r, clip)
    im = plt.imread(dut_read.clip_files(r, clip)["background"])
    a = np.asarray(fmap.A)

    def to_px(xf: np.ndarray, yf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = a.T @ np.vstack([xf, yf])  # A is orthonormal: inverse = transpose
        return (q[0] + fmap.origin[0] + off[0]) * ratio, (q[1] + fmap.origin[1] + off[1]) * ratio

    return _ClipView(site, clip, off, ratio, im, to_px)


def dut_background(p: Pair, root: str | None = None) -> tuple[np.ndarray, PixelMap] | None:
    """The background image of a DUT pair's clip and the map from the crossing frame
    (m) to its pixels, or None when the DUT folder is not found. Used to draw real and
    simulated paths over the site (this module, fitting.study.figures)."""
    v = _clip_view(p, root)
    return None if v is None else (v.image, v.to_px)


def _dut_panel(ax, p: Pair, root: str | None) -> bool:  # type: ignore[no-untyped-def]
    v = _clip_view(p, root)
    if v is None:
        return False
    site, clip, off, ratio, im, to_px = v
    ax.imshow(im)
    for name, xs, ys in (
        ("west kerb", [site.west_kerb_x] * 2, [0, 30]),
        ("centre line", [site.centre_line_x] * 2, [0, 30]),
        ("parking edge", [site.parking_edge_x] * 2, [0, 30]),
        ("east kerb", [site.east_kerb_x] * 2, [0, 30]),
    ):
        ax.plot((np.array(xs) + off[0]) * ratio, (np.array(ys) + off[1]) * ratio, "y--", lw=0.8)
        ax.text((xs[0] + off[0]) * ratio, 12, name, color="y", fontsize=6, rotation=90)
    zx = np.array([site.zebra_x_min, site.zebra_x_max, site.zebra_x_max, site.zebra_x_min,
                   site.zebra_x_min]) + off[0]
    zy = np.array([site.zebra_y_min, site.zebra_y_min, site.zebra_y_max, site.zebra_y_max,
                   site.zebra_y_min]) + off[1]
    ax.plot(zx * ratio, zy * ratio, "c-", lw=1, label="annotated zebra")
    _context(ax, p, to_px)
    vx, vy = to_px(p.veh_x, p.veh_y)
    px, py = to_px(p.ped_x, p.ped_y)
    ax.plot(vx, vy, "r-", lw=2, label="vehicle")
    ax.plot(px, py, "b-", lw=2, label="pedestrian")
    ax.plot(vx[0], vy[0], "ro", mfc="none", ms=9)
    ax.plot(px[0], py[0], "bo", mfc="none", ms=9)
    ox, oy = to_px(np.array([0.0]), np.array([0.0]))
    ax.plot(ox, oy, "w+", ms=12)
    ax.set_xlim(0, im.shape[1])
    ax.set_ylim(im.shape[0], 0)
    ax.set_title(f"clip {clip:02d} background (image pixels)", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    ax.set_axis_off()
    return True


def plot_pair(p: Pair, out: str, root: str | None = None) -> None:
    with_bg = p.source == "dut"
    fig, axes = plt.subplots(1, 2 if with_bg else 1, figsize=(14 if with_bg else 8, 6))
    axes = np.atleast_1d(axes)
    _frame_panel(axes[-1], p)
    if with_bg and not _dut_panel(axes[0], p, root):
        axes[0].text(0.5, 0.5, "DUT folder not found", ha="center")
        axes[0].set_axis_off()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m data.plot", description=__doc__.split("\n")[0])
    ap.add_argument("csv")
    ap.add_argument("--pair", required=True, help="pair_id to draw")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--root", default=None, help="DUT folder for the background image")
    args = ap.parse_args(argv)
    try:
        if Path(args.out).is_dir():
            raise ValueError(f"--out {args.out}: is a folder; name the PNG file to write")
        check_writable(args.out, "--out")  # before any work
        p = load_set(args.csv).by_id(args.pair)
        plot_pair(p, args.out, args.root)
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
