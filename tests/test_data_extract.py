"""Extraction pipeline on synthetic clips: the paper's stages and the crowd relaxation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from data.canonical.load import load_set, write_set
from data.extract import IDENTITY, Clip, Track, clips_from_set, extract_pairs, main
from pedmujoco.world.geometry import SiteGeometry

DT = 0.1
SITE = SiteGeometry()


def veh_track(tid: int, x0: float = 24.0, v: float = 3.0, n: int = 150, k0: int = 0) -> Track:
    k = np.arange(k0, k0 + n)
    t = (k - k0) * DT
    return Track("veh", tid, k, x0 - v * t, np.zeros(n), np.full(n, v), np.full(n, np.pi))


def ped_track(tid: int, x0: float = -1.0, y0: float = -5.0, v: float = 1.0, n: int = 150,
              k0: int = 0, vx: float = 0.0) -> Track:
    k = np.arange(k0, k0 + n)
    t = (k - k0) * DT
    speed = np.hypot(vx, v)
    return Track("ped", tid, k, x0 + vx * t, y0 + v * t, np.full(n, speed),
                 np.full(n, np.arctan2(v, vx)))


def clip(peds: list[Track], vehs: list[Track], name: str = "c") -> Clip:
    return Clip(name, "synthetic", DT, peds, vehs, lambda v, p: (IDENTITY, SITE, {}))


def test_one_to_one_pair_survives_with_a_6s_window() -> None:
    res = extract_pairs([clip([ped_track(1)], [veh_track(7)])])
    assert res.stages["matched"] == 1 and res.stages["pairs"] == 1
    (p,) = res.set.pairs
    assert len(p) == 61 and p.duration == pytest.approx(6.0)
    assert p.meta["ped_track_id"] == 1 and p.meta["veh_track_id"] == 7
    # synchronised start: the vehicle enters its 25 m zone at once, the pedestrian
    # (at |x| = 1 m) too, so the window starts at clip time 0.
    assert p.meta["time_offset_s"] == 0.0
    assert p.ped_y[0] == pytest.approx(-5.0) and p.veh_x[0] == pytest.approx(24.0)
    np.testing.assert_allclose(p.veh_heading, np.pi)
    np.testing.assert_allclose(p.ped_heading, 0.0, atol=1e-12)  # straight across = 0


def test_strict_drops_a_vehicle_with_two_pedestrians_relaxed_keeps_one() -> None:
    c = clip([ped_track(1), ped_track(2, x0=2.0, y0=-6.5)], [veh_track(7)])
    strict = extract_pairs([c], strict=True)
    assert strict.stages["links"] == 2 and strict.stages["matched"] == 0
    relaxed = extract_pairs([c], strict=False)
    assert relaxed.stages["matched"] == 2 and relaxed.stages["pairs"] == 1
    (p,) = relaxed.set.pairs
    assert p.meta["crowd_size"] == 2
    assert p.meta["n_others_within_10m"] >= 1  # the other pedestrian is 3 m away
    assert len(extract_pairs([c], strict=False, per_vehicle=None).set) == 2


def test_strict_drops_a_pedestrian_with_two_vehicles() -> None:
    c = clip([ped_track(1)], [veh_track(7), veh_track(8, x0=20.0)])
    assert extract_pairs([c]).stages["matched"] == 0


def test_thresholds_are_arguments() -> None:
    far_ped = ped_track(1, x0=-15.0)  # 15 m from the crossing: in the 20 m zone only
    c = clip([far_ped], [veh_track(7)])
    assert extract_pairs([c]).stages["links"] == 1
    assert extract_pairs([c]).stages["windowed"] == 0  # never within the 10 m truncation
    assert extract_pairs([c], truncate_dx=16.0).stages["pairs"] == 1
    assert extract_pairs([c], ped_max_dx=10.0).stages["links"] == 0


def test_short_overlap_is_dropped_and_window_is_a_parameter() -> None:
    c = clip([ped_track(1, n=50)], [veh_track(7)])  # 4.9 s of pedestrian
    assert extract_pairs([c]).stages["windowed"] == 0
    res = extract_pairs([c], window_s=4.0)
    assert res.stages["pairs"] == 1 and len(res.set.pairs[0]) == 41


def test_truncation_keeps_the_pedestrian_within_10m() -> None:
    ped = ped_track(1, x0=-14.0, y0=-6.0, v=0.4, vx=1.2, n=200)  # walks along x, then across
    res = extract_pairs([clip([ped], [veh_track(7, v=2.0, n=200)])])
    (p,) = res.set.pairs
    assert np.all(np.abs(p.ped_x) <= 10.0 + 1e-9)
    assert p.ped_x[0] == pytest.approx(-10.0, abs=0.13)  # starts where it enters the zone


def test_parked_vehicle_is_dropped() -> None:
    res = extract_pairs([clip([ped_track(1)], [veh_track(7, x0=8.0, v=0.05)])])
    assert res.stages["vehicles_moving"] == 0 and len(res.set) == 0


def test_relaxed_needs_the_pedestrian_to_cross_in_front() -> None:
    # the vehicle has passed the crossing before the pedestrian reaches its lane
    late = ped_track(1, y0=-5.0, v=1.0, n=150)
    fast = veh_track(7, x0=6.0, v=6.0, n=150)
    assert extract_pairs([clip([late], [fast])], strict=False).stages["matched"] == 0


def test_canonical_input_rewindows(tmp_path: Path) -> None:
    first = extract_pairs([clip([ped_track(1)], [veh_track(7)])], window_s=8.0)
    f = tmp_path / "eight.csv"
    write_set(first.set, f)
    again = extract_pairs(clips_from_set(load_set(f)), window_s=6.0)
    (p,) = again.set.pairs
    assert len(p) == 61
    np.testing.assert_allclose(p.veh_x, first.set.pairs[0].veh_x[:61], atol=1e-6)


def test_cli_writes_the_file_and_prints_stages(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    src = tmp_path / "src.csv"
    write_set(extract_pairs([clip([ped_track(1)], [veh_track(7)])], window_s=8.0).set, src)
    out = tmp_path / "out.csv"
    assert main(["--source", "canonical", "--root", str(src), "--strict", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "matched 1" in printed and "pairs 1" in printed
    s = load_set(out)
    assert len(s) == 1 and s.extra["extraction"]["stages"]["pairs"] == 1
