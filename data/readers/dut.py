"""Reader for the public DUT crosswalk data (``../shared/data/dut``; see its README).

Why each step:
- the raw CSVs are validated cell by cell (file, row, column named) because a bad
  cell would otherwise end up as a silent outlier in fitting;
- tracks are resampled from 23.976 fps to the simulator's ``dt = 0.1 s`` on one
  clip-wide grid, so pedestrian and vehicle samples line up exactly;
- the drone frame moves by up to ~2 m between clips, so positions are shifted into
  the reference clip's frame with the offsets annotated in ``data/readers/dut_site.txt``;
- each (vehicle, pedestrian) gets its own crossing frame: origin at the crossing
  point on the vehicle's lane centre, the vehicle approaching from +x, the
  pedestrian crossing towards +y (a reflection when needed), and its own site
  geometry (near/far kerb depend on the lane and on the walking direction).
"""

from __future__ import annotations

import csv
import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from data.canonical.load import MAX_SPEED, DataFormatError
from data.extraction.tracks import Clip, FrameMap, Track
from data.readers.sources import DUT
from pedmujoco.world.geometry import SiteGeometry

FPS = 23.976  # frames per second of the DUT videos
DT = 0.1  # s, resampled step
PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_ROOT = PROJECT_ROOT / ".." / "shared" / "data" / "dut"
SITE_FILE = Path(__file__).with_name("dut_site.txt")
ENV_VAR = DUT.env_var  # "PEDMUJOCO_DUT"
PED_COLUMNS = ("id", "frame", "label", "x_est", "y_est", "vx_est", "vy_est")
VEH_COLUMNS = ("id", "frame", "label", "x_est", "y_est", "psi_est", "vel_est")
CROSSER_Y_MARGIN = 3.0  # m beyond the zebra along the road where a crossing still counts
VEH_THROUGH_MARGIN = 3.0  # m: a vehicle must come this close to the crossing line
MIN_OFFSET_NCC = 0.5  # an estimated clip offset needs this correlation (annotated: 0.67-1.0)


def resolve_root(root: str | os.PathLike[str] | None = None) -> Path:
    """``root`` if given, else ``$PEDMUJOCO_DUT``, else ``../shared/data/dut``."""
    given = root is not None or bool(os.environ.get(ENV_VAR))
    if root is None:
        root = os.environ.get(ENV_VAR) or DEFAULT_ROOT
    p = Path(root)
    if not (p / "trajectories_filtered").is_dir():
        raise FileNotFoundError(DUT.missing_message(p, given, "trajectories_filtered/"))
    return p.resolve()


@dataclass(frozen=True)
class DutSite:
    """The annotation in ``dut_site.txt`` (reference-clip image metres)."""

    reference_clip: int
    road_axis: tuple[float, float]
    crossing_y: float
    zebra_y_min: float
    zebra_y_max: float
    zebra_x_min: float
    zebra_x_max: float
    west_kerb_x: float
    centre_line_x: float
    parking_edge_x: float
    east_kerb_x: float
    stripe_width: float
    offsets: dict[int, tuple[float, float]]
    path: str = str(SITE_FILE)  # the annotation file, for messages

    @property
    def crossing_point(self) -> tuple[float, float]:
        return (self.centre_line_x, self.crossing_y)

    def lane_centre_x(self, southbound: bool) -> float:
        """Right-hand traffic: southbound (image-down) on the west half."""
        if southbound:
            return (self.west_kerb_x + self.centre_line_x) / 2
        return (self.centre_line_x + self.parking_edge_x) / 2

    def lane_width(self, southbound: bool) -> float:
        if southbound:
            return self.centre_line_x - self.west_kerb_x
        return self.parking_edge_x - self.centre_line_x


def load_site(path: str | os.PathLike[str] = SITE_FILE) -> DutSite:
    vals: dict[str, list[float]] = {}
    offsets: dict[int, tuple[float, float]] = {}
    for line_no, raw in enumerate(Path(path).read_text().splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, rhs = line.partition("=")
        if not sep:
            raise ValueError(f"{path}: row {line_no}: expected 'key = value', got {raw!r}")
        try:
            nums = [float(v) for v in rhs.split()]
        except ValueError:
            raise ValueError(f"{path}: row {line_no}, column {key.strip()!r}: bad number") from None
        key = key.strip()
        if key.startswith("offset_"):
            offsets[int(key[7:])] = (nums[0], nums[1])
        else:
            vals[key] = nums
    try:
        return DutSite(
            reference_clip=int(vals["reference_clip"][0]),
            road_axis=(vals["road_axis"][0], vals["road_axis"][1]),
            offsets=offsets,
            path=str(path),
            **{
                k: vals[k][0]
                for k in (
                    "crossing_y", "zebra_y_min", "zebra_y_max", "zebra_x_min", "zebra_x_max",
                    "west_kerb_x", "centre_line_x", "parking_edge_x", "east_kerb_x",
                    "stripe_width",
                )
            },
        )
    except KeyError as e:
        raise ValueError(f"{path}: missing key {e}") from None


def clip_files(root: Path, clip: int) -> dict[str, Path]:
    t = root / "trajectories_filtered"
    return {
        "ped": t / f"intersection_{clip:02d}_traj_ped_filtered.csv",
        "veh": t / f"intersection_{clip:02d}_traj_veh_filtered.csv",
        "ratio": root / "ratios" / f"intersection_{clip:02d}_ratio_pixel2meter.txt",
        "background": root / "backgrounds" / f"intersection_{clip:02d}_background_GSOC.png",
    }


def available_clips(root: Path) -> list[int]:
    return sorted(
        int(p.name.split("_")[1]) for p in (root / "trajectories_filtered").glob("*_ped_*.csv")
    )


def read_raw(path: Path, kind: str) -> dict[int, dict[str, np.ndarray]]:
    """Raw DUT CSV -> {track id: column arrays}, validated (file, row, column named)."""
    cols = PED_COLUMNS if kind == "ped" else VEH_COLUMNS
    out: dict[int, dict[str, list[float]]] = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader, [])]
        for c in cols:
            if c not in header:
                raise DataFormatError(f"{path}: row 1, column {c!r}: missing column")
        idx = {c: header.index(c) for c in cols}
        last: dict[int, int] = {}
        for row, rec in enumerate(reader, start=2):
            if len(rec) != len(header):
                raise DataFormatError(f"{path}: row {row}: {len(rec)} fields, header has {len(header)}")
            label = rec[idx["label"]].strip()
            if label != kind:
                raise DataFormatError(
                    f"{path}: row {row}, column 'label': unknown agent {label!r} (expected {kind!r})"
                )
            vals: dict[str, float] = {}
            for c in cols:
                if c == "label":
                    continue
                try:
                    v = float(rec[idx[c]])
                except ValueError:
                    raise DataFormatError(
                        f"{path}: row {row}, column {c!r}: not a number: {rec[idx[c]]!r}"
                    ) from None
                if not math.isfinite(v):
                    raise DataFormatError(f"{path}: row {row}, column {c!r}: not finite ({v})")
                vals[c] = v
            speed_col = "vx_est" if kind == "ped" else "vel_est"
            speed = math.hypot(vals["vx_est"], vals["vy_est"]) if kind == "ped" else abs(vals["vel_est"])
            if speed > MAX_SPEED:
                raise DataFormatError(
                    f"{path}: row {row}, column {speed_col!r}: speed {speed:.1f} m/s > {MAX_SPEED}"
                )
            tid = int(vals["id"])
            fr = int(vals["frame"])
            if tid in last and fr <= last[tid]:
                raise DataFormatError(
                    f"{path}: row {row}, column 'frame': time does not increase "
                    f"({last[tid]} -> {fr}) for track {tid}"
                )
            last[tid] = fr
            d = out.setdefault(tid, {c: [] for c in cols if c not in ("id", "label")})
            for c, v in vals.items():
                if c != "id":
                    d[c].append(v)
    return {tid: {c: np.asarray(v) for c, v in d.items()} for tid, d in out.items()}


def _resample(kind: str, tid: int, d: dict[str, np.ndarray], offset: tuple[float, float]) -> Track | None:
    """Linear interpolation of the frame-rate track onto t = k * DT (clip time)."""
    t = (d["frame"] - 1.0) / FPS
    k = np.arange(math.ceil(t[0] / DT - 1e-9), math.floor(t[-1] / DT + 1e-9) + 1)
    if len(k) < 2:
        return None
    tk = k * DT
    x = np.interp(tk, t, d["x_est"]) - offset[0]
    y = np.interp(tk, t, d["y_est"]) - offset[1]
    if kind == "ped":
        vx, vy = np.interp(tk, t, d["vx_est"]), np.interp(tk, t, d["vy_est"])
        speed, heading = np.hypot(vx, vy), np.arctan2(vy, vx)
    else:
        heading = np.interp(tk, t, np.unwrap(d["psi_est"]))
        speed = np.abs(np.interp(tk, t, d["vel_est"]))
    return Track(kind, tid, k.astype(int), x, y, speed, heading)


def _is_crosser(site: DutSite, tr: Track) -> bool:
    """The pedestrian crosses the carriageway's centre line on (or near) the zebra."""
    s = tr.x - site.centre_line_x
    idx = np.flatnonzero(np.sign(s[:-1]) != np.sign(s[1:]))
    lo, hi = site.zebra_y_min - CROSSER_Y_MARGIN, site.zebra_y_max + CROSSER_Y_MARGIN
    return bool(np.any((tr.y[idx] >= lo) & (tr.y[idx] <= hi)))


def pair_frame(site: DutSite, southbound: bool, east: bool) -> tuple[FrameMap, SiteGeometry]:
    """Crossing frame and site of a pair whose vehicle drives south (image-down) or
    north and whose pedestrian walks east (image-right) or west."""
    c = site.lane_centre_x(southbound)
    s_ped = 1.0 if east else -1.0
    d = -1.0 if southbound else 1.0
    fmap = FrameMap((c, site.crossing_y), ((0.0, d), (s_ped, 0.0)))
    kerbs = sorted((s_ped * (site.west_kerb_x - c), s_ped * (site.east_kerb_x - c)))
    geo = SiteGeometry(
        lane_width=site.lane_width(southbound),
        crossing_width=site.zebra_y_max - site.zebra_y_min,
        kerb_near_y=kerbs[0],
        kerb_far_y=kerbs[1],
        stripe_width=site.stripe_width,
    )
    return fmap, geo


def frame_from_meta(site: DutSite, meta: dict[str, Any]) -> FrameMap:
    """The frame of an extracted pair, rebuilt from its metadata (for plotting)."""
    return pair_frame(site, meta["veh_direction"] == "south", meta["ped_direction"] == "east")[0]


def make_frame_for(site: DutSite, clip_meta: dict[str, Any] | None = None):  # type: ignore[no-untyped-def]
    """Build the per-pair crossing frame (see module docstring); ``clip_meta`` is
    added to every pair's metadata (e.g. an estimated clip offset)."""
    clip_meta = dict(clip_meta or {})

    def frame_for(veh: Track, ped: Track) -> tuple[FrameMap, SiteGeometry, dict[str, Any]] | None:
        near = np.abs(veh.y - site.crossing_y) <= VEH_THROUGH_MARGIN
        on_road = (veh.x >= site.west_kerb_x) & (veh.x <= site.parking_edge_x)
        sel = near & on_road
        if not sel.any():
            return None
        southbound = bool(np.mean(np.sin(veh.heading[sel])) > 0)  # image y points south
        east = bool(ped.x[-1] > ped.x[0])
        fmap, geo = pair_frame(site, southbound, east)
        extra = {
            "veh_direction": "south" if southbound else "north",
            "ped_direction": "east" if east else "west",
            **clip_meta,
        }
        return fmap, geo, extra

    return frame_for


def load_clips(
    root: str | os.PathLike[str] | None = None,
    clips: Sequence[int] | None = None,
    site: DutSite | None = None,
) -> list[Clip]:
    """All (or the given) DUT clips as pipeline input, in reference-clip metres."""
    r = resolve_root(root)
    site = site or load_site()
    out = []
    for n in clips or available_clips(r):
        files = clip_files(r, n)
        off, clip_meta = clip_offset(r, n, site)
        tracks: dict[str, list[Track]] = {"ped": [], "veh": []}
        for kind in ("ped", "veh"):
            for tid, d in read_raw(files[kind], kind).items():
                tr = _resample(kind, tid, d, off)
                if tr is not None:
                    tracks[kind].append(tr)
        crossers = [p for p in tracks["ped"] if _is_crosser(site, p)]
        others = [p for p in tracks["ped"] if not _is_crosser(site, p)]
        out.append(
            Clip(f"dut{n:02d}", "dut", DT, crossers, tracks["veh"],
                 make_frame_for(site, clip_meta), others)
        )
    return out


class OffsetEstimatedWarning(UserWarning):
    """A clip had no annotated offset; the background estimate is used instead."""


def clip_offset(root: Path, clip: int, site: DutSite
                ) -> tuple[tuple[float, float], dict[str, Any]]:
    """The clip's offset (m) against the reference clip, and what to record in its
    pairs' metadata. Annotated offsets (``dut_site.txt``) are used as they are; a clip
    without one (the public clips 14-17) gets ``estimate_offset()`` with a warning,
    and its pairs carry ``offset_estimated_m = [dx, dy]`` and ``offset_ncc``. An
    estimate whose correlation is below MIN_OFFSET_NCC is refused: annotate the clip."""
    off = site.offsets.get(clip)
    if off is not None:
        return off, {}
    files = clip_files(root, clip)
    for key in ("ratio", "background"):
        if not files[key].exists():
            raise ValueError(f"{site.path}: no offset_{clip:02d} for clip {clip}, and it cannot "
                             f"be estimated: {files[key]} missing")
    dx, dy, ncc = estimate_offset(root, clip, site)
    if ncc < MIN_OFFSET_NCC:
        raise ValueError(f"{site.path}: no offset_{clip:02d} for clip {clip}, and the estimate "
                         f"({dx:.2f}, {dy:.2f}) m matches the reference zebra poorly (ncc "
                         f"{ncc:.2f} < {MIN_OFFSET_NCC}): annotate offset_{clip:02d}")
    warnings.warn(f"{site.path}: no offset_{clip:02d} for clip {clip}; using the offset "
                  f"estimated from its background: {dx:.2f} {dy:.2f} m (ncc {ncc:.2f}); it "
                  "is recorded in the pairs' metadata as 'offset_estimated_m'",
                  OffsetEstimatedWarning, stacklevel=3)
    return (dx, dy), {"offset_estimated_m": [round(dx, 3), round(dy, 3)],
                      "offset_ncc": round(ncc, 3)}


def estimate_offset(root: Path, clip: int, site: DutSite | None = None, res: float = 0.05
                    ) -> tuple[float, float, float]:
    """Step 2 of dut_site.txt: the clip's shift against the reference clip's zebra
    (normalised cross-correlation of high-passed backgrounds). Returns (dx, dy, ncc)."""
    import matplotlib.pyplot as plt  # deferred: only the offset estimate reads images
    from scipy import ndimage, signal

    site = site or load_site()

    def load(n: int) -> np.ndarray:
        f = clip_files(root, n)
        ratio = float(f["ratio"].read_text().split()[0])
        im = plt.imread(f["background"])[..., :3].mean(-1)
        h, w = im.shape
        ys, xs = np.mgrid[0 : h / ratio : res, 0 : w / ratio : res]
        g = ndimage.map_coordinates(im, [ys * ratio, xs * ratio], order=1)
        return g - ndimage.gaussian_filter(g, 0.5 / res)

    x0, x1, y0, y1 = 10.0, 20.0, 5.5, 13.5
    ref = load(site.reference_clip)
    tpl = ref[int(y0 / res) : int(y1 / res), int(x0 / res) : int(x1 / res)]
    tpl = (tpl - tpl.mean()) / tpl.std()
    img = load(clip)
    ones = np.ones_like(tpl)
    num = signal.fftconvolve(img, tpl[::-1, ::-1], mode="valid")
    s1 = signal.fftconvolve(img, ones, mode="valid")
    s2 = signal.fftconvolve(img**2, ones, mode="valid")
    sd = np.sqrt(np.maximum(s2 / tpl.size - (s1 / tpl.size) ** 2, 1e-12))
    ncc = num / (tpl.size * sd)
    i, j = np.unravel_index(int(ncc.argmax()), ncc.shape)
    return float(j * res - x0), float(i * res - y0), float(ncc.max())


def ratio(root: Path, clip: int) -> float:
    """Pixels per metre of a clip's background."""
    return float(clip_files(root, clip)["ratio"].read_text().split()[0])
