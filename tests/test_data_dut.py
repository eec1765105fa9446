"""DUT reader and extraction on the real data (skipped when ../shared/data/dut is absent),
and the raw reader's validation on small files written here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import DUT_ROOT, needs_dut

from data.canonical.load import DataFormatError, load_set
from data.extract import extract_pairs
from data.readers import dut, dut_frame, dut_offset, dut_read

ROOT = DUT_ROOT


@pytest.fixture(scope="module")
def clips():  # type: ignore[no-untyped-def]
    return dut.load_clips(ROOT)


@pytest.fixture(scope="module")
def relaxed(clips):  # type: ignore[no-untyped-def]
    return extract_pairs(clips, strict=False)


def _meets(site: dut_frame.DutSite, c, veh) -> bool:  # type: ignore[no-untyped-def]
    """Independent check in image metres: some crossing pedestrian passes the
    vehicle's lane centre on the zebra while the vehicle is still before the zebra,
    driving in its lane for the 3 s before (a vehicle turning in from the cross road,
    DUT clip 10, is not an approach the crossing-frame model can represent)."""
    on_road = (veh.x >= site.west_kerb_x) & (veh.x <= site.parking_edge_x)
    near = on_road & (np.abs(veh.y - site.crossing_y) <= 3.0)
    if veh.speed.max() < 0.5 or not near.any():
        return False
    south = np.mean(np.sin(veh.heading[near])) > 0
    lane_x = site.lane_centre_x(bool(south))
    for p in c.peds:
        s = p.x - lane_x
        for i in np.flatnonzero(np.sign(s[:-1]) != np.sign(s[1:])):
            if not site.zebra_y_min <= p.y[i] <= site.zebra_y_max:
                continue
            j = np.flatnonzero(veh.k == p.k[i])
            if len(j) == 0:
                continue
            before = veh.y[j[0]] < site.crossing_y if south else veh.y[j[0]] > site.crossing_y
            half = site.lane_width(bool(south)) / 2 + 1.0
            lead = slice(max(j[0] - 30, 0), j[0] + 1)
            in_lane = j[0] >= 30 and bool(np.all(np.abs(veh.x[lead] - lane_x) <= half))
            if before and in_lane:
                return True
    return False


@needs_dut
def test_every_moving_vehicle_meeting_a_pedestrian_gives_a_pair(clips, relaxed) -> None:  # type: ignore[no-untyped-def]
    site = dut_frame.load_site()
    got = {(p.meta["clip"], p.meta["veh_track_id"]) for p in relaxed.set}
    meeting = [(c.clip, v.track_id) for c in clips for v in c.vehs if _meets(site, c, v)]
    assert len(meeting) >= 4, meeting
    assert set(meeting) <= got


@needs_dut
def test_pairs_are_in_the_crossing_frame(relaxed) -> None:  # type: ignore[no-untyped-def]
    assert len(relaxed.set) >= 5
    for p in relaxed.set:
        assert p.veh_x[0] > 0, p.pair_id  # upstream
        # approaching or stopped (dut11 yields), never reversing; the filtered position
        # of a stopped vehicle jitters by millimetres
        assert np.all(np.diff(p.veh_x) <= 0.05) and p.veh_x[-1] <= p.veh_x[0], p.pair_id
        assert np.all(np.cos(p.veh_heading) < 0), p.pair_id  # heading towards -x
        assert np.median(np.cos(p.veh_heading)) < -0.7, p.pair_id  # mostly along the road
        assert np.all(np.abs(p.veh_y) < p.site.lane_width / 2 + 0.5), p.pair_id
        assert p.ped_y[0] < 0, p.pair_id  # near side
        assert p.ped_y[-1] > p.ped_y[0] + 1.0, p.pair_id  # crossing towards +y
        assert np.median(np.cos(p.ped_heading)) > 0, p.pair_id
        assert p.site.kerb_near_y <= -p.site.lane_width / 2
        assert len(p) == 61 and p.dt == 0.1


@needs_dut
def test_strict_is_a_subset_setting_and_counts_are_reported(clips, relaxed) -> None:  # type: ignore[no-untyped-def]
    strict = extract_pairs(clips, strict=True)
    assert strict.stages["pedestrians"] == relaxed.stages["pedestrians"] > 100
    assert strict.stages["links"] == relaxed.stages["links"]
    assert 0 < strict.stages["pairs"] <= relaxed.stages["pairs"]
    for p in strict.set:
        assert p.meta["crowd_size"] == 1


@needs_dut
def test_offsets_match_the_images_and_the_parked_cars(clips) -> None:  # type: ignore[no-untyped-def]
    site = dut_frame.load_site()
    for n in (1, 6, 10):
        dx, dy, ncc = dut_offset.estimate_offset(ROOT, n, site)
        assert (dx, dy) == pytest.approx(site.offsets[n], abs=0.06)
        assert ncc > 0.6
    # independent of the images: the parked cars sit still across clips
    parked = [(v.x.mean(), v.y.mean()) for c in clips for v in c.vehs if v.speed.max() < 0.5]
    assert len(parked) >= 10
    xy = np.array(parked)
    for centre in ((21.3, 8.0), (21.4, 5.1)):
        d = np.hypot(xy[:, 0] - centre[0], xy[:, 1] - centre[1])
        assert np.sum(d < 0.3) >= 5


@needs_dut
def test_cli_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from data import extract, plot

    out = tmp_path / "dut.csv"
    assert extract.main(["--source", "dut", "--root", str(ROOT), "--out", str(out)]) == 0
    assert "pairs" in capsys.readouterr().out
    s = load_set(out)
    fig = tmp_path / "pair.png"
    assert plot.main([str(out), "--pair", s.pairs[0].pair_id, "--out", str(fig)]) == 0
    assert fig.stat().st_size > 10_000


def test_env_variable_and_missing_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(dut_read.ENV_VAR, str(tmp_path))
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        dut_read.resolve_root()
    (tmp_path / "trajectories_filtered").mkdir()
    assert dut_read.resolve_root() == tmp_path.resolve()


PED_HEADER = "id,frame,label,x_est,y_est,vx_est,vy_est"


@pytest.mark.parametrize(
    ("row", "column", "match"),
    [
        ("0,3,car,5.0,7.0,1.0,0.0", "label", "unknown agent"),
        ("0,3,ped,5.0,nan,1.0,0.0", "y_est", "not finite"),
        ("0,3,ped,5.0,7.0,61.0,0.0", "vx_est", "speed"),
        ("0,1,ped,5.0,7.0,1.0,0.0", "frame", "does not increase"),
    ],
)
def test_raw_reader_names_file_row_column(tmp_path: Path, row: str, column: str, match: str) -> None:
    f = tmp_path / "intersection_01_traj_ped_filtered.csv"
    f.write_text("\n".join([PED_HEADER, "0,1,ped,5.0,7.0,1.0,0.0", "0,2,ped,5.04,7.0,1.0,0.0",
                            row]) + "\n")
    with pytest.raises(DataFormatError) as e:
        dut_read.read_raw(f, "ped")
    msg = str(e.value)
    assert str(f) in msg and "row 4" in msg and repr(column) in msg and match in msg


def test_raw_reader_missing_column(tmp_path: Path) -> None:
    f = tmp_path / "v.csv"
    f.write_text("id,frame,label,x_est,y_est,psi_est\n0,1,veh,1,2,0\n")
    with pytest.raises(DataFormatError, match=r"v\.csv: row 1, column 'vel_est'"):
        dut_read.read_raw(f, "veh")


def test_resampling_to_dt() -> None:
    frames = np.arange(1, 49)  # 2 s at 23.976 fps
    d = {"frame": frames.astype(float), "x_est": frames * 0.05, "y_est": np.zeros(48),
         "vx_est": np.full(48, 0.05 * dut.FPS), "vy_est": np.zeros(48)}
    tr = dut._resample("ped", 0, d, (0.0, 0.0))
    assert tr is not None
    assert np.all(np.diff(tr.k) == 1)
    t = tr.k * dut.DT
    # x = 0.05 * frame, frame = 1 + t * fps: linear interpolation is exact
    np.testing.assert_allclose(tr.x, 0.05 * (1 + t * dut.FPS), atol=1e-9)
    np.testing.assert_allclose(tr.speed, 0.05 * dut.FPS)


@needs_dut
def test_kde_over_dut_start_states(clips) -> None:  # type: ignore[no-untyped-def]
    from scipy.stats import ks_2samp

    from data.derived.kde import DEFAULT_FEATURES, PhysicalBounds, StartStateKDE

    s = extract_pairs(clips, strict=False, per_vehicle=None).set
    kde = StartStateKDE.from_set(s)
    samples = kde.sample_n(np.random.default_rng(0), 2000)
    assert all(PhysicalBounds().valid(x) for x in samples)
    # ~90 pairs but only 6 distinct vehicles: the vehicle marginals are a few clumps
    # that any smooth KDE spreads out (KS 0.18 / 0.16 measured), the pedestrian ones
    # are ~90 distinct values and must match as on the synthetic data.
    limits = {"ped_x": 0.15, "ped_y": 0.15, "ped_speed": 0.15, "veh_x": 0.22, "veh_speed": 0.22}
    for f in DEFAULT_FEATURES:
        d = [getattr(p.start_state(), f) for p in s]
        assert ks_2samp(d, [getattr(x, f) for x in samples]).statistic < limits[f], f
