"""CQUT-PVI reader: synthetic events in the upstream layout (CRLF, 16 cells with an
empty tail, mixed 0.1/0.2 s sampling, spreadsheet errors, outliers), and the
extraction on the real file (skipped when ../shared/data/cqut is absent)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from data.canonical.load import DataFormatError, load_set, write_set
from data.readers import cqut

CONFLICT = np.array([15.0, 8.0])  # m, site frame: where the pedestrian crosses the vehicle's path
ROAD = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])  # vehicle travel
ACROSS = np.array([-ROAD[1], ROAD[0]])


def _rows(ev: int, dt: float, duration: float, ped_sign: float = 1.0, veh_speed: float = 5.0,
          radius: float | None = None) -> list[list[str]]:
    """One event: the vehicle drives along ROAD through CONFLICT (20 m upstream at t=0),
    the pedestrian walks along ``ped_sign * ACROSS`` through CONFLICT at t = 2.5 s.
    With ``radius`` the vehicle instead drives a circle of that radius through CONFLICT."""
    t = np.arange(int(round(duration / dt)) + 1) * dt
    s = veh_speed * t - 20.0  # m, vehicle arc length relative to the conflict point
    if radius is None:
        veh = CONFLICT + s[:, None] * ROAD
    else:
        centre = CONFLICT + radius * ACROSS
        a = s / radius
        veh = centre - radius * (np.cos(a)[:, None] * ACROSS - np.sin(a)[:, None] * ROAD)
    ped = CONFLICT + (1.2 * (t - 2.5))[:, None] * (ped_sign * ACROSS)
    out = []
    for i in range(len(t)):
        d = float(np.hypot(*(ped[i] - veh[i])))
        out.append([str(ev), f"{ped[i, 0]:.4f}", f"{ped[i, 1]:.4f}", "1.2", "0", "0",
                    f"{veh[i, 0]:.4f}", f"{veh[i, 1]:.4f}", f"{veh_speed}", "0", "0",
                    f"{d:.6f}", "1.5", "", "", ""])
    return out


def _write(path: Path, events: list[list[list[str]]]) -> Path:
    text = "".join("\t".join(r) + "\r\n" for ev in events for r in ev)
    path.write_bytes(text.encode())
    return path


@pytest.fixture()
def fixture_file(tmp_path: Path) -> Path:
    good01 = _rows(1, 0.1, 6.0)  # 0.1 s, pedestrian crossing towards +ACROSS
    good02 = _rows(2, 0.2, 6.0, ped_sign=-1.0)  # 0.2 s, walking the other way
    good02[3][12] = "#DIV/0!"  # in the PET column, which the reader does not use: kept
    div0 = _rows(3, 0.2, 6.0)
    div0[5][3] = "#DIV/0!"  # pedestrian speed
    fast = _rows(4, 0.1, 6.0)
    fast[7][8] = "171.6"  # vehicle speed, m/s
    empty = _rows(5, 0.2, 6.0)
    empty[2][7] = ""  # an empty vehicle y
    ambiguous = _rows(6, 0.15, 6.0)  # written every 0.15 s: neither 0.1 nor 0.2 s
    outlier = _rows(7, 0.2, 6.0)
    outlier[10][2] = "163.7"  # the pedestrian's y jumps 150 m for one row
    curved = _rows(8, 0.2, 6.0, radius=15.0)  # a right turn through the conflict point
    events = [good01, good02, div0, fast, empty, ambiguous, outlier, curved]
    return _write(tmp_path / "CP9.txt", events)


def test_fixture_frame_time_axis_and_drop_counts(fixture_file: Path) -> None:
    events, rep = cqut.read_events(files=[fixture_file])
    assert rep.events == 8
    assert {k: v for k, v in rep.dropped.items() if v} == {
        "bad_cell": 2, "speed_above_60": 1, "interval_ambiguous": 1, "position_jump": 1,
        "curved_path": 1,
    }
    assert "row 98, column 'ped_speed'" in rep.examples["bad_cell"]  # event 3, row 6
    assert "column 'veh_speed'" in rep.examples["speed_above_60"]
    assert rep.stages()["straight"] == 2
    by_id = {e.event: e for e in events}
    assert sorted(by_id) == [1, 2]
    assert by_id[1].dt_raw == pytest.approx(0.1) and by_id[2].dt_raw == pytest.approx(0.2)
    for e in events:
        # time axis: 0.1 s grid over the whole event (6 s, whatever the raw sampling)
        assert np.array_equal(e.ped.k, np.arange(61)) and np.array_equal(e.veh.k, e.ped.k)
        fm = e.frame.fmap
        px, py = fm.positions(e.ped.x, e.ped.y)
        vx, vy = fm.positions(e.veh.x, e.veh.y)
        i = 25  # t = 2.5 s, when the pedestrian is on the vehicle's path
        assert px[i] == pytest.approx(0.0, abs=1e-3) and py[i] == pytest.approx(0.0, abs=1e-3)
        assert np.all(np.diff(py) > 0.1)  # crossing towards +y at 1.2 m/s
        assert np.allclose(px, 0.0, atol=1e-3)  # straight across
        assert np.allclose(vy, 0.0, atol=1e-3)  # the vehicle drives on y = 0 ...
        assert vx[0] == pytest.approx(20.0, abs=1e-3)  # ... from +x (20 m upstream at t = 0)
        assert np.allclose(np.diff(vx), -0.5, atol=1e-3)  # towards -x at 5 m/s
        assert np.allclose(np.cos(fm.headings(e.veh.heading)), -1.0, atol=1e-6)
        assert np.allclose(np.sin(fm.headings(e.ped.heading)), 1.0, atol=1e-6)
    # the frame's +y is the vehicle's right (it drives towards -x): event 1's pedestrian
    # walks to the vehicle's left (+ACROSS), so its frame is a reflection; event 2's is not
    assert by_id[1].frame.fmap.reflected and not by_id[2].frame.fmap.reflected


def test_fixture_extraction_writes_a_loadable_set(fixture_file: Path, tmp_path: Path) -> None:
    res, loaded = cqut.extract(files=[fixture_file], window_s=4.0)
    assert res.stages["pairs"] == 2
    out = tmp_path / "c.csv"
    write_set(res.set, out)
    s = load_set(out)
    assert s.source == "cqut" and s.dt == pytest.approx(0.1)
    for p in s:
        assert len(p) == 41 and p.t[-1] == pytest.approx(4.0)
        assert p.veh_x[0] > 0 and p.ped_y[0] < 0 and np.all(np.diff(p.veh_x) < 0)
    assert s.extra["reader"]["dropped"]["curved_path"] == 1
    from data.plot import main as plot_main  # no background image exists for CQUT

    png = tmp_path / "pair.png"
    assert plot_main([str(out), "--pair", s.pairs[0].pair_id, "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_path_of_radius_15m_is_curved_and_a_gentle_one_is_not() -> None:
    """The 20 deg threshold over 16 m of path: a 15 m turn is refused, 100 m accepted."""
    for radius, curved in ((15.0, True), (100.0, False)):
        rows = _rows(1, 0.2, 6.0, radius=radius)
        cells = {c: np.array([float(r[i]) for r in rows])
                 for i, c in enumerate(cqut.COLUMNS) if i > 0}
        frame, reason = cqut.event_frame(cells)
        assert (reason == "curved_path") is curved, (radius, reason)


def test_structure_errors_name_file_row_and_column(tmp_path: Path) -> None:
    rows = _rows(1, 0.1, 2.0)
    short = [r[:10] for r in rows]
    with pytest.raises(DataFormatError, match=r"CP9.txt: row 1: 10 cells"):
        cqut.read_file(_write(tmp_path / "CP9.txt", [short]))
    a, b = _rows(1, 0.1, 1.0), _rows(2, 0.1, 1.0)
    with pytest.raises(DataFormatError, match=r"row 23, column 'event': rows of event 1"):
        cqut.read_file(_write(tmp_path / "CP9.txt", [a, b, a[:1]]))
    for text in ("x", "inf", "1.5"):
        bad = _rows(1, 0.1, 1.0)
        bad[0][0] = text
        with pytest.raises(DataFormatError, match=r"row 1, column 'event'"):
            cqut.read_file(_write(tmp_path / "CP9.txt", [bad]))


def test_root_without_data_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no CQUT-PVI data"):
        cqut.resolve_root(tmp_path)


# --------------------------------------------------------------------------- real data

try:
    ROOT: Path | None = cqut.resolve_root()
except FileNotFoundError:
    ROOT = None
needs_cqut = pytest.mark.skipif(ROOT is None, reason="CQUT data not found")


@needs_cqut
def test_real_extraction_yields_150_pairs_of_4s(tmp_path: Path) -> None:
    out = tmp_path / "cqut.csv"
    assert cqut.main(str(ROOT), 4.0, str(out)) == 0
    s = load_set(out)
    assert len(s) >= 150
    assert all(p.duration >= 4.0 - 1e-9 for p in s)
    for p in s:  # every pair starts as an approach and the pedestrian crosses y = 0 near x = 0
        assert p.veh_x[0] > 0 and p.ped_y[0] < 0
    lane = s.site.lane_width
    assert 3.0 <= lane <= 7.0  # a single (wide) slip lane, not a multi-lane road
    # the simulator's start-state model takes the set as it is (training uses it)
    from data.derived.kde import PhysicalBounds, StartStateKDE

    kde = StartStateKDE.from_set(s)
    assert all(PhysicalBounds().valid(x) for x in kde.sample_n(np.random.default_rng(0), 50))


def test_cli_reads_a_folder_skips_superseded_files_and_uses_the_env_var(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--root`` or ``$PEDMUJOCO_CQUT`` take an upstream-like folder: ``X_v2.txt``
    replaces ``X.txt``; each file gets its own site; the stage counts are printed."""
    from data.extract import main

    root = tmp_path / "CQUT-PVI"
    root.mkdir()
    _write(root / "CP1.txt", [_rows(1, 0.2, 6.0), _rows(2, 0.2, 6.0)])
    _write(root / "CP1_v2.txt", [_rows(1, 0.1, 6.0), _rows(2, 0.2, 6.0, ped_sign=-1.0),
                                 _rows(3, 0.2, 6.0, radius=15.0)])
    _write(root / "NCP1.txt", [_rows(7, 0.2, 6.0), _rows(8, 0.1, 6.0, veh_speed=6.0)])
    (root / "README.txt").write_text("not data\n")
    monkeypatch.setenv(cqut.ENV_VAR, str(root))
    out = tmp_path / "c.csv"
    assert main(["--source", "cqut", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "events 5 -> cells_ok 5" in text and "straight 4" in text
    assert "not read (a _v2 revision is present): CP1.txt" in text
    assert "pairs 4" in text
    s = load_set(out)
    assert sorted(p.meta["file"] for p in s) == ["CP1_v2.txt"] * 2 + ["NCP1.txt"] * 2
    assert set(s.extra["site_basis"]) == {"CP1_v2.txt", "NCP1.txt"}


def test_cli_error_names_the_file_and_row(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from data.extract import main

    rows = _rows(1, 0.1, 2.0)
    rows[4] = rows[4] + ["surplus"]
    _write(tmp_path / "CP1.txt", [rows])
    assert main(["--source", "cqut", "--root", str(tmp_path), "--out",
                 str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert "CP1.txt: row 5, column 16: cell beyond the 13 data cells" in err
    assert not (tmp_path / "c.csv").exists()
