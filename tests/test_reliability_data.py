"""Issue 12, data items: a data set's two files are one unit (5), the canonical loader
names every bad input (9), DUT clips without an annotated offset (12), and the
extraction CLI's output checks and re-extraction (13). See docs/reliability.md."""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import DUT_ROOT, needs_dut, synthetic_pair, synthetic_set

from data.canonical.load import DataFormatError, load_set, make_set, meta_path, write_set
from data.extract import extract_pairs, main
from data.readers import dut, dut_frame, dut_offset
from pedmujoco.tools import atomic

ROOT = DUT_ROOT


@pytest.fixture
def umask_022() -> Iterator[None]:
    old = os.umask(0o022)
    yield
    os.umask(old)


def _written(tmp_path: Path) -> Path:
    f = tmp_path / "s.csv"
    write_set(synthetic_set(), f)
    return f


# ------------------------------------------------------------------ item 5: one unit


def test_out_that_is_a_folder_leaves_no_orphan_meta(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    src = _written(tmp_path)
    d = tmp_path / "D"
    (d / "d.csv").mkdir(parents=True)
    assert main(["--source", "canonical", "--root", str(src), "--out", str(d / "d.csv")]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in d.iterdir()) == ["d.csv"]  # no d.meta.json beside it


def test_meta_path_that_is_a_folder_writes_neither_file(tmp_path: Path) -> None:
    out = tmp_path / "x.csv"
    meta_path(out).mkdir()
    with pytest.raises(ValueError, match=r"x\.meta\.json: is a folder"):
        write_set(synthetic_set(), out)
    assert not out.exists()


def test_failed_second_rename_puts_the_first_file_back(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    f = _written(tmp_path)
    before = (f.read_bytes(), meta_path(f).read_bytes())
    real = os.replace
    calls: list[int] = []

    def flaky(a, b):  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) == 2:  # the second file of the pair fails to land
            raise OSError("disk full")
        return real(a, b)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    new = make_set([synthetic_pair("other")], "synthetic", 0.1)
    with pytest.raises(OSError, match="disk full"):
        write_set(new, f)
    monkeypatch.setattr(atomic.os, "replace", real)
    assert (f.read_bytes(), meta_path(f).read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv", "s.meta.json"]
    # and a first write that fails leaves no file at all
    calls.clear()
    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(OSError):
        write_set(new, tmp_path / "fresh.csv")
    monkeypatch.setattr(atomic.os, "replace", real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv", "s.meta.json"]


# ------------------------------------------------------------------ item 13: CLI output


def test_out_with_a_trailing_slash_is_refused(tmp_path: Path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    src = _written(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["--source", "canonical", "--root", str(src), "--out", "sub/"]) == 2
    assert "sub/: is a folder" in capsys.readouterr().err
    assert not (tmp_path / "sub").exists() and not (tmp_path / "sub.meta.json").exists()


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_output_files_follow_the_umask(tmp_path: Path, mask: int, mode: int) -> None:
    old = os.umask(mask)
    try:
        f = _written(tmp_path)
        atomic.atomic_write_text(tmp_path / "note.txt", "x")
    finally:
        os.umask(old)
    for p in (f, meta_path(f), tmp_path / "note.txt"):
        assert stat.S_IMODE(p.stat().st_mode) == mode, p


def test_replacing_a_file_keeps_its_mode(tmp_path: Path, umask_022: None) -> None:
    f = _written(tmp_path)
    f.chmod(0o640)
    write_set(synthetic_set(), f)
    assert stat.S_IMODE(f.stat().st_mode) == 0o640


def _yielding_set(tmp_path: Path) -> Path:
    """Two 6 s pairs: one crossing, one whose pedestrian waits (never reaches the lane
    centre in the window) in front of a vehicle that stops: the pairs relaxed matching
    and the parked-vehicle test would drop on a second pass."""
    crossing = synthetic_pair("c1_v2_p1", n=61)
    waiting = synthetic_pair("c2_v3_p4", n=61, ped_v=0.2, veh_v0=0.45, veh_a=-0.05,
                             veh_x0=6.0)
    waiting.meta.update(clip="c2", ped_track_id=4, veh_track_id=3, time_offset_s=12.5,
                        n_others_within_10m=7, crowd_size=3)
    f = tmp_path / "in.csv"
    write_set(make_set([crossing, waiting], "synthetic", 0.1), f)
    return f


def test_re_extracting_a_canonical_set_is_stable(tmp_path: Path) -> None:
    f = _yielding_set(tmp_path)
    once, twice = tmp_path / "once.csv", tmp_path / "twice.csv"
    assert main(["--source", "canonical", "--root", str(f), "--out", str(once)]) == 0
    assert main(["--source", "canonical", "--root", str(once), "--out", str(twice)]) == 0
    a, b = load_set(f), load_set(once)
    assert [p.pair_id for p in b] == ["c1_v2_p1", "c2_v3_p4"]  # no pair lost, ids unchanged
    assert once.read_bytes() == f.read_bytes() == twice.read_bytes()
    for p, q in zip(a, b, strict=True):
        assert q.meta == p.meta  # clip, track ids, place in the clip, crowd: kept
    metas = [json.loads(meta_path(x).read_text()) for x in (f, once, twice)]
    assert metas[0]["pairs"] == metas[1]["pairs"] == metas[2]["pairs"]
    assert metas[0]["site"] == metas[2]["site"]
    # the first extraction's record is kept (not nested deeper on every pass)
    assert metas[2]["extra"]["input_extraction"] == metas[1]["extra"]["extraction"]
    thrice = tmp_path / "thrice.csv"
    assert main(["--source", "canonical", "--root", str(twice), "--out", str(thrice)]) == 0
    assert meta_path(thrice).read_bytes() == meta_path(twice).read_bytes()


def test_re_extracting_with_a_shorter_window_moves_the_time_offset(tmp_path: Path) -> None:
    f = _yielding_set(tmp_path)
    out = tmp_path / "w4.csv"
    assert main(["--source", "canonical", "--root", str(f), "--window", "4", "--out",
                 str(out)]) == 0
    s = load_set(out)
    assert [len(p) for p in s] == [41, 41]
    assert s.by_id("c2_v3_p4").meta["time_offset_s"] == pytest.approx(12.5)  # window at 0


# ------------------------------------------------------------------ item 9: the loader


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    f = _written(tmp_path)
    ref = load_set(f)
    for p in (f, meta_path(f)):
        p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    s = load_set(f)
    assert [p.pair_id for p in s] == [p.pair_id for p in ref]
    np.testing.assert_array_equal(s.pairs[0].veh_x, ref.pairs[0].veh_x)


def _edit_meta(f: Path, **changes: object) -> None:
    m = json.loads(meta_path(f).read_text())
    m.update(changes)
    meta_path(f).write_text(json.dumps(m))


@pytest.mark.parametrize("pairs", [[1, 2], {"p0": {}}, ["p0"], None])
def test_pairs_not_a_list_of_objects_is_named(tmp_path: Path, pairs: object) -> None:
    f = _written(tmp_path)
    _edit_meta(f, pairs=pairs)
    with pytest.raises(DataFormatError, match=r"s\.meta\.json: key 'pairs' must be a list of "
                                              "objects"):
        load_set(f)


@pytest.mark.parametrize(("key", "value"), [("dt", True), ("format_version", True)])
def test_booleans_are_not_numbers(tmp_path: Path, key: str, value: object) -> None:
    f = _written(tmp_path)
    _edit_meta(f, **{key: value})
    with pytest.raises(DataFormatError, match=rf"s\.meta\.json: .*{key}|format"):
        load_set(f)


def test_boolean_site_field_is_refused(tmp_path: Path) -> None:
    f = _written(tmp_path)
    m = json.loads(meta_path(f).read_text())
    m["site"]["lane_width"] = True
    meta_path(f).write_text(json.dumps(m))
    with pytest.raises(ValueError, match=r"s\.meta\.json: site: field 'lane_width'"):
        load_set(f)


def test_bad_pair_entry_types_are_named(tmp_path: Path) -> None:
    f = _written(tmp_path)
    m = json.loads(meta_path(f).read_text())
    m["pairs"][1]["time_offset_s"] = "soon"
    meta_path(f).write_text(json.dumps(m))
    with pytest.raises(DataFormatError, match=r"pairs\[1\] \(p1\): 'time_offset_s'"):
        load_set(f)


def test_non_utf8_byte_names_file_row_and_column(tmp_path: Path) -> None:
    f = _written(tmp_path)
    lines = f.read_bytes().split(b"\n")
    cells = lines[6].split(b",")
    cells[3] = b"1.5\xb0"  # a Latin-1 degree sign in ped_y
    lines[6] = b",".join(cells)
    f.write_bytes(b"\n".join(lines))
    with pytest.raises(DataFormatError) as e:
        load_set(f)
    msg = str(e.value)
    assert str(f) in msg and "row 7" in msg and "'ped_y'" in msg and "0xb0" in msg


def test_non_utf8_meta_is_named(tmp_path: Path) -> None:
    f = _written(tmp_path)
    meta_path(f).write_bytes(meta_path(f).read_bytes().replace(b'"synthetic"', b'"synth\xe9"'))
    with pytest.raises(DataFormatError, match=r"s\.meta\.json: row \d+: byte 0xe9"):
        load_set(f)


def _mutate(path: Path, line: int, column: str, value: str) -> None:
    rows = path.read_text().splitlines()
    header = rows[0].split(",")
    cells = rows[line - 1].split(",")
    cells[header.index(column)] = value
    rows[line - 1] = ",".join(cells)
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [("veh_heading", "-50", "outside [0, 2*pi)"), ("veh_heading", "6.3", "outside [0, 2*pi)"),
     ("ped_heading", "4.0", "outside [-pi, pi]")],
)
def test_heading_out_of_range_is_named(tmp_path: Path, column: str, value: str,
                                       message: str) -> None:
    f = _written(tmp_path)
    _mutate(f, 9, column, value)
    with pytest.raises(DataFormatError) as e:
        load_set(f)
    msg = str(e.value)
    assert str(f) in msg and "row 9" in msg and repr(column) in msg and message in msg


def test_pair_starting_at_1000s_is_named(tmp_path: Path) -> None:
    f = _written(tmp_path)
    rows = f.read_text().splitlines()
    out = [rows[0]]
    for r in rows[1:]:  # shift every time of pair p1 by 1000 s: steps stay dt
        c = r.split(",")
        if c[0] == "p1":
            c[1] = f"{float(c[1]) + 1000:.6f}"
        out.append(",".join(c))
    f.write_text("\n".join(out) + "\n")
    first = next(i for i, r in enumerate(out, start=1) if r.startswith("p1,"))
    with pytest.raises(DataFormatError) as e:
        load_set(f)
    msg = str(e.value)
    assert str(f) in msg and f"row {first}" in msg and "'t'" in msg and "must start at 0" in msg


def test_duplicated_column_is_named(tmp_path: Path) -> None:
    f = _written(tmp_path)
    rows = [r + "," + r.split(",")[2] for r in f.read_text().splitlines()]  # ped_x twice
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(DataFormatError, match=r"s\.csv: row 1, column 'ped_x': duplicated"):
        load_set(f)


# ------------------------------------------------------------------ item 12: DUT offsets


@needs_dut
def test_clip_without_annotated_offset_uses_the_estimate(tmp_path: Path) -> None:
    site_copy = tmp_path / "dut_site.txt"
    text = dut_frame.SITE_FILE.read_text()
    site_copy.write_text("\n".join(ln for ln in text.splitlines()
                                   if not ln.startswith("offset_04")) + "\n")
    site = dut_frame.load_site(site_copy)
    assert 4 not in site.offsets
    annotated = dut_frame.load_site().offsets[4]
    # with the shipped site file clip 4's annotation is used as it is, and nothing is recorded
    assert dut_offset.clip_offset(ROOT, 4, dut_frame.load_site()) == (annotated, {})
    with pytest.warns(dut_offset.OffsetEstimatedWarning, match=r"no offset_04 for clip 4"):
        clips = dut.load_clips(ROOT, clips=[4], site=site)
    res = extract_pairs(clips, strict=False)
    assert len(res.set) >= 1
    for p in res.set:
        est = p.meta["offset_estimated_m"]
        assert est == pytest.approx(annotated, abs=0.1)
        assert p.meta["offset_ncc"] > dut_offset.MIN_OFFSET_NCC
    # the tracks moved by the estimate, not by a default of zero
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an annotated clip does not warn
        ref = dut.load_clips(ROOT, clips=[4])
    assert "offset_estimated_m" not in extract_pairs(ref, strict=False).set.pairs[0].meta
    d = ref[0].vehs[0].x - clips[0].vehs[0].x
    np.testing.assert_allclose(d, est[0] - annotated[0], atol=1e-3 + 1e-9)


def test_clip_without_offset_or_background_is_a_clear_error(tmp_path: Path) -> None:
    site = dut_frame.DutSite(9, (0.0, 1.0), 9.25, 6.5, 12.0, 13.3, 22.7, 10.8, 15.05, 19.3, 23.9,
                       0.35, {9: (0.0, 0.0)}, path="my_site.txt")
    with pytest.raises(ValueError, match=r"my_site\.txt: no offset_14 for clip 14, and it "
                                         r"cannot be estimated: .*intersection_14_ratio"):
        dut_offset.clip_offset(tmp_path, 14, site)


def test_unwritable_out_is_refused_before_any_work(tmp_path: Path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import data.canonical.load as canonical

    ro = tmp_path / "ro"
    ro.mkdir()
    # root may write anywhere, so the permission answer is simulated for this folder
    real = os.access
    monkeypatch.setattr(canonical.os, "access",
                        lambda p, m: False if Path(p) == ro else real(p, m))
    missing = tmp_path / "missing.csv"  # would fail later: the --out check comes first
    assert main(["--source", "canonical", "--root", str(missing), "--out",
                 str(ro / "x.csv")]) == 2
    assert "ro: folder is not writable" in capsys.readouterr().err
    assert list(ro.iterdir()) == []


@needs_dut
def test_re_extracting_the_dut_set_keeps_all_its_pairs(tmp_path: Path) -> None:
    first = tmp_path / "dut.csv"
    assert main(["--source", "dut", "--root", str(ROOT), "--out", str(first)]) == 0
    again = tmp_path / "again.csv"
    assert main(["--source", "canonical", "--root", str(first), "--out", str(again)]) == 0
    a, b = load_set(first), load_set(again)
    assert len(a) >= 5  # the vehicles that yield (e.g. dut11) are among them
    assert [p.pair_id for p in b] == [p.pair_id for p in a]
    assert again.read_bytes() == first.read_bytes()
    assert [p.meta for p in b] == [p.meta for p in a]


@needs_dut
def test_pair_of_an_estimated_clip_can_be_plotted_on_its_background(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from data import plot

    site = dut_frame.load_site()
    site = dataclasses.replace(site, offsets={k: v for k, v in site.offsets.items() if k != 4})
    with pytest.warns(dut_offset.OffsetEstimatedWarning):
        res = extract_pairs(dut.load_clips(ROOT, clips=[4], site=site), strict=False)
    f = tmp_path / "est.csv"
    write_set(res.set, f)
    monkeypatch.setattr(dut_frame, "load_site", lambda *a, **k: site)  # the site the user has
    fig = tmp_path / "p.png"
    assert plot.main([str(f), "--pair", res.set.pairs[0].pair_id, "--root", str(ROOT),
                      "--out", str(fig)]) == 0
    assert fig.stat().st_size > 10_000
    # the figure's background panel: the clip's image, both tracks on it, placed by the
    # estimate the pair records (the site the user has no longer annotates clip 4)
    pair = res.set.pairs[0]
    assert "offset_estimated_m" in pair.meta
    bg = plot.dut_background(pair, str(ROOT))
    assert bg is not None
    image, to_px = bg
    h, w = image.shape[:2]
    for x, y in ((pair.ped_x, pair.ped_y), (pair.veh_x, pair.veh_y)):
        u, v = to_px(x, y)
        assert np.all((u >= 0) & (u < w) & (v >= 0) & (v < h)), (u, v, image.shape)
