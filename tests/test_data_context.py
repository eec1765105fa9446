"""Context tracks in the canonical format (issue 31): a v2 set's round trip, a v1 set as
before, a pair's slice, the context file's validation naming file, row and column, the plot."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_pair, synthetic_set

from data.canonical.context import KIND_PED, KIND_VEH, ContextTracks
from data.canonical.load import (
    DataFormatError,
    InteractionSet,
    context_path,
    load_set,
    make_set,
    meta_path,
    write_set,
)
from pedmujoco.tools import atomic


def _context(n: int, dt: float = 0.1) -> ContextTracks:
    """Two road users over a pair of ``n`` samples: a pedestrian walking along +x at
    1.2 m/s from (-5, 3) m for the whole span, and a vehicle parked at (8, 3) m for its
    second half (id 3, as the pedestrian's: ids are per kind)."""
    t = np.round(np.arange(n) * dt, 9)
    h = n // 2
    return ContextTracks(
        track_id=np.full(n + (n - h), 3), kind=np.r_[np.full(n, KIND_PED), np.full(n - h, KIND_VEH)],
        t=np.r_[t, t[h:]], x=np.r_[-5.0 + 1.2 * t, np.full(n - h, 8.0)], y=np.full(n + n - h, 3.0),
        speed=np.r_[np.full(n, 1.2), np.zeros(n - h)], heading=np.r_[np.zeros(n), np.full(n - h, np.pi)])


def _with_context(s: InteractionSet) -> InteractionSet:
    pairs = [dataclasses.replace(p, context=_context(len(p), p.dt)) for p in s.pairs]
    pairs[0] = dataclasses.replace(pairs[0], context=ContextTracks.empty())  # alone in its clip
    return make_set(pairs, s.source, s.dt, extra=s.extra)


@pytest.fixture
def v2(tmp_path: Path) -> Path:
    f = tmp_path / "s.csv"
    write_set(_with_context(synthetic_set()), f)
    return f


def test_v2_round_trip_is_byte_identical_and_keeps_the_tracks(v2: Path, tmp_path: Path) -> None:
    s = load_set(v2)
    assert s.has_context and len(s.pairs[0].context) == 0  # type: ignore[arg-type]
    c = s.pairs[1].context
    assert c is not None and c.n_tracks == 2
    ped = c.of_kind("ped")
    np.testing.assert_allclose(ped.speed, 1.2)
    np.testing.assert_allclose(ped.x, -5.0 + 1.2 * ped.t, atol=1e-6)
    assert c.of_kind("veh").t.min() == pytest.approx(s.pairs[1].duration / 2, abs=0.1)
    out = tmp_path / "again.csv"
    write_set(s, out)
    for a, b in ((v2, out), (meta_path(v2), meta_path(out)), (context_path(v2), context_path(out))):
        assert a.read_bytes() == b.read_bytes()


# sha256 of ``synthetic_set()`` written by the writer before context existed (commit 214d668,
# the branch point of issue 31): a set without context must still be these bytes
V1_SHA256 = {"s.csv": "563b783c0fffd596db741a555c07de47d92442940929738579db47ba548c70b8",
             "s.meta.json": "8352c3c3a675f09f163019e7c097db3b0333e090555f2073915d97186bb4d345"}


def test_v1_files_are_the_bytes_written_before_context_existed(tmp_path: Path) -> None:
    f = tmp_path / "s.csv"
    write_set(synthetic_set(), f)
    assert sorted(x.name for x in tmp_path.iterdir()) == sorted(V1_SHA256)
    for name, sha in V1_SHA256.items():
        assert hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() == sha, name
    write_set(load_set(f), tmp_path / "again.csv")  # and a v1 set loaded and written again
    assert (tmp_path / "again.csv").read_bytes() == f.read_bytes()
    assert meta_path(tmp_path / "again.csv").read_bytes() == meta_path(f).read_bytes()


def test_a_set_without_context_is_v1_as_before(v2: Path, tmp_path: Path) -> None:
    plain = tmp_path / "plain.csv"
    write_set(synthetic_set(), plain)
    assert plain.read_bytes() == v2.read_bytes()  # context leaves the main CSV alone
    meta = json.loads(meta_path(plain).read_text())
    assert meta["format_version"] == 1 and "context" not in meta
    assert not context_path(plain).exists()
    s, src = load_set(plain), synthetic_set()
    assert not s.has_context and all(p.context is None for p in s)
    for p, q in zip(src, s, strict=True):
        np.testing.assert_allclose(q.veh_speed, p.veh_speed, atol=1e-6)
    skipped = load_set(v2, context=False)  # a v2 set read without its context
    assert not skipped.has_context
    write_set(skipped, tmp_path / "v1.csv")
    assert meta_path(tmp_path / "v1.csv").read_bytes() == meta_path(plain).read_bytes()


def test_a_context_file_saved_by_a_spreadsheet_loads(v2: Path) -> None:
    """UTF-8 with a byte-order mark and CRLF line ends ("CSV UTF-8"), as for the main CSV."""
    want = load_set(v2).by_id("p1").context
    cpath = context_path(v2)
    data = b"\xef\xbb\xbf" + cpath.read_bytes().replace(b"\n", b"\r\n")
    cpath.write_bytes(data)
    meta = json.loads(meta_path(v2).read_text())
    meta["context"]["sha256"] = hashlib.sha256(data).hexdigest()
    meta_path(v2).write_text(json.dumps(meta))
    got = load_set(v2).by_id("p1").context
    assert want is not None and got is not None
    for col in ("track_id", "kind", "t", "x", "y", "speed", "heading"):
        np.testing.assert_array_equal(getattr(got, col), getattr(want, col))


def test_pairs_share_one_copy_of_the_context_rows(v2: Path) -> None:
    ps = load_set(v2).pairs
    assert ps[1].context is not None and ps[2].context is not None
    assert np.shares_memory(ps[1].context.x.base, ps[2].context.x.base)


def test_a_context_without_some_kind_has_no_track_of_it() -> None:
    """A clip with pedestrians only: its vehicles are no track, not an error (and nobody at
    all is no track either), while its pedestrians are each one track."""
    c = _context(61)
    peds = c.of_kind("ped")
    assert len(peds) and {t.kind for t in peds.tracks()} == {"ped"}
    assert list(peds.of_kind("veh").tracks()) == []
    assert list(ContextTracks.empty().tracks()) == []


def test_a_slice_keeps_the_context_of_its_samples_on_its_clock() -> None:
    p = synthetic_pair("p", n=61)
    p = dataclasses.replace(p, context=_context(len(p)))
    seg = p.slice(20, 41)  # 2.0 .. 4.0 s
    c = seg.context
    assert c is not None and c.t.min() == 0.0 and c.t.max() == pytest.approx(2.0)
    ped = c.of_kind("ped")
    np.testing.assert_allclose(ped.x, -5.0 + 1.2 * (ped.t + 2.0), atol=1e-9)
    veh = c.of_kind("veh")  # parked from 3.0 s of the pair: 1.0 s into the slice
    assert veh.t.min() == pytest.approx(1.0)


def test_context_outside_the_pairs_span_is_refused() -> None:
    p = synthetic_pair("p", n=11)
    with pytest.raises(ValueError, match=r"pair p: context times .* outside the pair's span"):
        dataclasses.replace(p, context=_context(21))


def _edit_context(path: Path, line: int, column: str, value: str) -> None:
    """Change one cell of the context file and record its new hash, as a converter would."""
    cpath = context_path(path)
    lines = cpath.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    data = ("\n".join(lines) + "\n").encode()
    cpath.write_bytes(data)
    meta = json.loads(meta_path(path).read_text())
    meta["context"]["sha256"] = hashlib.sha256(data).hexdigest()
    meta_path(path).write_text(json.dumps(meta))


@pytest.mark.parametrize(
    ("line", "column", "value", "message"),
    [
        (5, "x", "nan", "not finite"),
        (6, "y", "abc", "not a number"),
        (7, "kind", "vehicle", "kind must be one of ('ped', 'veh') (got 'vehicle')"),
        (8, "speed", "61", "speed outside"),
        (9, "heading", "7.0", "heading outside"),
        (10, "t", "0.850000", "not on the pair's grid"),
        (11, "t", "0.100000", "does not increase within a track"),
        (12, "pair_id", "ghost", "unknown pair"),
        (13, "track_id", "1.5", "not an integer"),
        (14, "pair_id", "#p1", "unknown pair '#p1'"),  # not a comment: no row is skipped
    ],
)
def test_bad_context_cell_names_file_row_column(v2: Path, line: int, column: str, value: str,
                                               message: str) -> None:
    _edit_context(v2, line, column, value)
    with pytest.raises(DataFormatError) as e:
        load_set(v2)
    msg = str(e.value)
    assert str(context_path(v2)) in msg and f"row {line}" in msg and repr(column) in msg
    assert message in msg
    assert len(msg.splitlines()) == 1


def test_a_track_split_in_two_is_named_where_it_comes_back(v2: Path) -> None:
    _edit_context(v2, 14, "track_id", "9")  # track 3's rows: 2..13, then 15..
    with pytest.raises(DataFormatError, match=r"row 15, column 'track_id': pair 'p1': rows of "
                                              r"track ped 3 are not contiguous"):
        load_set(v2)


def test_context_beyond_the_pairs_span_names_the_row(v2: Path) -> None:
    _edit_context(v2, 2, "t", "99.000000")
    with pytest.raises(DataFormatError, match=r"row 2, column 't': pair 'p1': time outside"):
        load_set(v2)


def test_a_changed_or_missing_context_file_is_named(v2: Path) -> None:
    cpath = context_path(v2)
    good = cpath.read_bytes()
    cpath.write_bytes(good.replace(b"1.200000", b"1.300000", 1))  # one speed, still valid
    with pytest.raises(DataFormatError) as e:
        load_set(v2)
    assert str(e.value).startswith(f"{cpath}: sha256 differs from the one in s.meta.json")
    cpath.write_bytes(good)
    assert load_set(v2).has_context  # the file as written loads again
    cpath.unlink()
    with pytest.raises(DataFormatError, match=r"context\.csv: context file missing"):
        load_set(v2)
    assert not load_set(v2, context=False).has_context  # the pairs still load without it


def test_the_context_file_of_another_set_is_refused(v2: Path, tmp_path: Path) -> None:
    other = tmp_path / "other" / "s.csv"
    s = load_set(v2)
    shifted = [dataclasses.replace(p, context=dataclasses.replace(p.context, x=p.context.x + 1.0))
               if p.context is not None else p for p in s.pairs]
    write_set(make_set(shifted, s.source, s.dt, extra=s.extra), other)  # same pairs, moved crowd
    context_path(v2).write_bytes(context_path(other).read_bytes())
    with pytest.raises(DataFormatError, match=r"s\.context\.csv: sha256 differs"):
        load_set(v2)


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({"rows": 5}, r"'rows' says 5, but s\.context\.csv holds \d+"),
        ({"tracks": 99}, r"'tracks' says 99, but s\.context\.csv holds 4"),
        ({"rows": -1}, r"'rows' must be a count"),
        ({"tracks": 4.5}, r"'tracks' must be a count"),
        ({"file": "x.csv"}, r"unknown key\(s\) \['file'\]"),
        ({"sha256": None}, r"must be an object with a 'sha256' string"),
    ],
)
def test_the_context_record_is_checked(v2: Path, record: dict, message: str) -> None:
    meta = json.loads(meta_path(v2).read_text())
    meta["context"].update(record)
    meta_path(v2).write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match=r"s\.meta\.json: key 'context'.*" + message):
        load_set(v2)


def test_a_hand_made_record_needs_only_the_hash(v2: Path) -> None:
    """README "Bring your own data": `"context": {"sha256": ...}` is enough."""
    meta = json.loads(meta_path(v2).read_text())
    meta["context"] = {"sha256": hashlib.sha256(context_path(v2).read_bytes()).hexdigest()}
    meta_path(v2).write_text(json.dumps(meta))
    c = load_set(v2).by_id("odd_site").context
    assert c is not None and c.n_tracks == 2


def test_a_failed_write_leaves_the_old_set_whole(v2: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Three files, one unit: meta.json (renamed last) failing to land puts the new CSV and
    context file back as they were, and a fresh destination is left empty."""
    before = {f: f.read_bytes() for f in (v2, meta_path(v2), context_path(v2))}
    real = os.replace

    def meta_fails(a, b):  # type: ignore[no-untyped-def]
        if str(b).endswith(".meta.json"):
            raise OSError("disk full")
        return real(a, b)

    monkeypatch.setattr(atomic.os, "replace", meta_fails)
    s = load_set(v2)
    moved = make_set([dataclasses.replace(p, context=ContextTracks.empty()) for p in s.pairs[1:]],
                     s.source, s.dt)
    with pytest.raises(OSError, match="disk full"):
        write_set(moved, v2)
    with pytest.raises(OSError, match="disk full"):
        write_set(moved, tmp_path / "fresh" / "f.csv")
    monkeypatch.setattr(atomic.os, "replace", real)
    assert {f: f.read_bytes() for f in before} == before
    assert load_set(v2).has_context
    assert sorted(x.name for x in v2.parent.iterdir()) == ["fresh", "s.context.csv", "s.csv",
                                                           "s.meta.json"]
    assert list((tmp_path / "fresh").iterdir()) == []


@pytest.mark.parametrize("change", ["drop_context", "v1_with_context"])
def test_version_and_context_key_go_together(v2: Path, change: str) -> None:
    meta = json.loads(meta_path(v2).read_text())
    if change == "drop_context":
        del meta["context"]
    else:
        meta["format_version"] = 1
    meta_path(v2).write_text(json.dumps(meta))
    with pytest.raises(DataFormatError, match=r"meta\.json: format v[12] with"):
        load_set(v2)


def test_the_plot_draws_and_counts_the_context(v2: Path) -> None:
    import matplotlib.pyplot as plt

    from data.plot import _frame_panel

    p = load_set(v2).by_id("p1")
    fig, ax = plt.subplots()
    _frame_panel(ax, p)
    labels = ax.get_legend_handles_labels()[1]
    paths = {line.get_color(): np.asarray(line.get_xydata()) for line in ax.get_lines()
             if line.get_linestyle() == "-" and line.get_color() in ("darkgreen", "darkorange")}
    plt.close(fig)
    assert "context pedestrians (1)" in labels and "context vehicles (1)" in labels
    c = p.context
    assert c is not None
    for colour, kind in (("darkgreen", "ped"), ("darkorange", "veh")):  # drawn where they are
        k = c.of_kind(kind)
        np.testing.assert_allclose(paths[colour], np.c_[k.x, k.y])
