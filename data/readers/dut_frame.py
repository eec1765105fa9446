"""The DUT site and each pair's crossing frame: the annotation in ``dut_site.txt``
(reference-clip image metres) and, from it, every (vehicle, pedestrian)'s own frame and site.

Why its own module: each pair gets its own crossing frame: origin at the crossing point
on the vehicle's lane centre, the vehicle approaching from +x, the pedestrian crossing
towards +y (a reflection when needed), and its own site geometry (near/far kerb depend on
the lane and on the walking direction). The reader builds the frames of its clips with
it, and ``python -m data.plot`` rebuilds an extracted pair's frame from its metadata.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from data.extraction.tracks import FrameMap, Track
from pedmujoco.world.geometry import SiteGeometry

SITE_FILE = Path(__file__).with_name("dut_site.txt")
VEH_THROUGH_MARGIN = 3.0  # m: a vehicle must come this close to the crossing line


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
