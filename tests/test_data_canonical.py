"""Canonical format: round trip, validation errors naming file/row/column, atomic writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_pair, synthetic_set

from data.canonical.load import (
    DataFormatError,
    load_set,
    make_set,
    meta_path,
    write_set,
)
from data.extract import main as extract_main
from pedmujoco.world.geometry import SiteGeometry


def test_round_trip_is_byte_identical(tmp_path: Path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_set(synthetic_set(), a)
    s = load_set(a)
    write_set(s, b)
    assert a.read_bytes() == b.read_bytes()
    assert meta_path(a).read_bytes() == meta_path(b).read_bytes()


def test_load_keeps_values_per_pair_site_and_meta(tmp_path: Path) -> None:
    src = synthetic_set()
    write_set(src, tmp_path / "s.csv")
    s = load_set(tmp_path / "s.csv")
    assert [p.pair_id for p in s] == [p.pair_id for p in src]
    assert s.site == SiteGeometry()  # the most common pair site
    assert s.by_id("odd_site").site.lane_width == 4.0
    for p, q in zip(src, s, strict=True):
        np.testing.assert_allclose(q.veh_x, p.veh_x, atol=1e-6)
        np.testing.assert_allclose(q.ped_y, p.ped_y, atol=1e-6)
        assert q.meta == p.meta
    assert s.extra == {"note": "test"}


def test_veh_accel_and_start_state_follow_the_kinematics() -> None:
    p = synthetic_pair(veh_v0=8.0, veh_a=-2.0)
    np.testing.assert_allclose(p.veh_accel[:30], -2.0, atol=1e-9)
    s = p.start_state(10)
    assert s.veh_speed == pytest.approx(6.0)
    assert s.veh_accel == pytest.approx(-2.0)
    assert s.ped_y == pytest.approx(-4.0 + 1.3)
    assert s.veh_x < 20.0


def _mutate(path: Path, line: int, column: str, value: str) -> None:
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    ("line", "column", "value", "message"),
    [
        (5, "ped_y", "nan", "not finite"),
        (7, "veh_speed", "61.0", "speed"),
        (9, "ped_speed", "-0.5", "speed"),
        (4, "t", "0.100000", "does not increase"),
        (6, "pair_id", "ghost", "unknown pair"),
        (8, "veh_x", "abc", "not a number"),
    ],
)
def test_bad_cell_names_file_row_column(
    tmp_path: Path, line: int, column: str, value: str, message: str
) -> None:
    f = tmp_path / "bad.csv"
    write_set(synthetic_set(), f)
    _mutate(f, line, column, value)
    with pytest.raises(DataFormatError) as e:
        load_set(f)
    msg = str(e.value)
    assert str(f) in msg and f"row {line}" in msg and repr(column) in msg and message in msg


def test_missing_column_is_named(tmp_path: Path) -> None:
    f = tmp_path / "bad.csv"
    write_set(synthetic_set(), f)
    lines = [",".join(r.split(",")[:-1]) for r in f.read_text().splitlines()]  # drop veh_heading
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=r"bad\.csv: row 1, column 'veh_heading'"):
        load_set(f)


def test_bad_input_leaves_nothing_at_out(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "bad.csv"
    write_set(synthetic_set(), f)
    _mutate(f, 12, "veh_speed", "99")
    out = tmp_path / "out.csv"
    assert extract_main(["--source", "canonical", "--root", str(f), "--out", str(out)]) == 2
    assert "row 12" in capsys.readouterr().err
    assert not out.exists() and not meta_path(out).exists()
    assert list(tmp_path.glob(".*tmp")) == []


def test_failed_write_keeps_the_old_file(tmp_path: Path) -> None:
    f = tmp_path / "s.csv"
    write_set(synthetic_set(), f)
    before = f.read_bytes()
    bad = make_set([synthetic_pair("has,comma")], "synthetic", 0.1)
    with pytest.raises(ValueError, match="has,comma"):
        write_set(bad, f)
    assert f.read_bytes() == before
    assert list(tmp_path.glob(".*tmp")) == []
