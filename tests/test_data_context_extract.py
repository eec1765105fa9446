"""Context tracks from the extraction (issue 31): a synthetic clip whose road users are known
exactly, the real DUT clips (skipped without ../shared/data/dut), the command's --context."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest
from conftest import DUT_ROOT, META, needs_dut, synthetic_pair

from data.canonical.context import KIND_PED, KIND_VEH, ContextTracks
from data.canonical.load import context_path, load_set, make_set, meta_path, write_set
from data.extract import main as extract_main
from data.extraction.pipeline import extract_pairs
from data.extraction.tracks import Clip, FrameMap, Track
from data.readers import dut
from pedmujoco.world.geometry import SiteGeometry

DT = 0.1  # s
# site frame -> crossing frame: a reflection about the crossing point (100, 50) m, so a wrong
# map (identity, rotation only) shows in positions and headings
FMAP = FrameMap((100.0, 50.0), ((-1.0, 0.0), (0.0, 1.0)))


def _walk(kind: str, tid: int, k0: int, k1: int, x0: float, y0: float, vx: float,
          vy: float) -> Track:
    """A road user at constant velocity (vx, vy) m/s given in the crossing frame, from
    (x0, y0) m at k = k0 to k = k1, stored in the site frame as a reader gives it."""
    k = np.arange(k0, k1 + 1)
    tau = (k - k0) * DT
    xf, yf = x0 + vx * tau, y0 + vy * tau
    speed = np.full(len(k), float(np.hypot(vx, vy)))
    return Track(kind, tid, k, 100.0 - xf, 50.0 + yf, speed, np.full(len(k), np.arctan2(vy, -vx)))


def _clip() -> Clip:
    ped = _walk("ped", 1, 0, 100, 0.0, -4.0, 0.0, 1.0)  # crosses at 1 m/s
    veh = _walk("veh", 2, 0, 100, 24.0, 0.0, -3.0, 0.0)  # approaches at 3 m/s
    parked = _walk("veh", 5, 0, 100, 8.0, 3.0, 0.0, 0.0)
    others = [
        _walk("ped", 2, 0, 100, -5.0, 3.0, 1.2, 0.0),  # walks along +x at 1.2 m/s; id of the vehicle
        _walk("ped", 7, 10, 30, 2.0, -3.0, 0.0, 0.8),  # its log ends inside the window
        _walk("ped", 8, 70, 90, 2.0, -3.0, 0.0, 0.8),  # after the window: not in the context
    ]
    return Clip("c1", "synthetic", DT, [ped], [veh, parked], lambda v, p: (FMAP, SiteGeometry(), {}),
                others)


@pytest.fixture(scope="module")
def pair():  # type: ignore[no-untyped-def]
    res = extract_pairs([_clip()], context=True)
    assert len(res.set) == 1
    return res.set.pairs[0]


def _track(p, kind: int, tid: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.flatnonzero((p.context.kind == kind) & (p.context.track_id == tid))


def test_a_context_walker_keeps_its_speed_path_and_heading(pair) -> None:  # type: ignore[no-untyped-def]
    r = _track(pair, KIND_PED, 2)
    c = pair.context
    assert len(r) == len(pair)  # present over the whole window
    np.testing.assert_allclose(c.speed[r], 1.2)
    np.testing.assert_allclose(c.x[r], -5.0 + 1.2 * c.t[r], atol=1e-9)  # crossing frame
    np.testing.assert_allclose(c.y[r], 3.0, atol=1e-9)
    np.testing.assert_allclose(np.cos(c.heading[r]), 1.0, atol=1e-9)  # along +x, math convention


def test_the_pairs_own_pedestrian_and_vehicle_are_not_in_its_context(pair) -> None:  # type: ignore[no-untyped-def]
    assert len(_track(pair, KIND_PED, 1)) == 0 and len(_track(pair, KIND_VEH, 2)) == 0
    assert {(k, t) for k, t, _ in pair.context.tracks()} == {("ped", 2), ("ped", 7), ("veh", 5)}


def test_context_spans_exactly_the_pairs_time_span(pair) -> None:  # type: ignore[no-untyped-def]
    c = pair.context
    assert c.t.min() == 0.0 and c.t.max() == pytest.approx(pair.duration)
    r = _track(pair, KIND_PED, 7)  # logged from 1 s to 3 s of the clip: the pair starts at 0
    np.testing.assert_allclose(c.t[r], np.arange(10, 31) * DT, atol=1e-9)
    parked = _track(pair, KIND_VEH, 5)
    np.testing.assert_allclose(c.speed[parked], 0.0)
    np.testing.assert_allclose(np.c_[c.x[parked], c.y[parked]], [[8.0, 3.0]] * len(parked))


def test_context_selects_nothing(pair) -> None:  # type: ignore[no-untyped-def]
    plain = extract_pairs([_clip()]).set.pairs[0]
    assert plain.context is None
    assert plain.pair_id == pair.pair_id and plain.meta == pair.meta
    np.testing.assert_array_equal(plain.veh_x, pair.veh_x)


def test_cqut_refuses_context_and_writes_nothing(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "c.csv"
    assert extract_main(["--source", "cqut", "--context", "--out", str(out)]) == 2
    assert "CQUT-PVI has no context" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_canonical_v1_set_has_no_context_to_re_window(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "v1.csv"
    write_set(extract_pairs([_clip()]).set, f)
    out = tmp_path / "out" / "o.csv"
    assert extract_main(["--source", "canonical", "--root", str(f), "--context",
                         "--out", str(out)]) == 2
    assert "carries no context tracks (format v1)" in capsys.readouterr().err
    assert not out.parent.exists()


def test_re_windowing_a_canonical_set_re_windows_its_context(tmp_path: Path) -> None:
    """A canonical pair whose vehicle enters its 25 m zone 1.25 s in (35 m out at 8 m/s):
    re-windowed to 4 s, it starts there, and so does its context, re-based to the new t = 0."""
    p = synthetic_pair("q", n=81, veh_x0=35.0, veh_v0=8.0, veh_a=0.0, meta=META)
    t = p.t
    walker = ContextTracks(np.full(len(t), 4), np.full(len(t), KIND_PED), t, -5.0 + 1.2 * t,
                           np.full(len(t), 3.0), np.full(len(t), 1.2), np.zeros(len(t)))
    f, out = tmp_path / "v2.csv", tmp_path / "w4.csv"
    write_set(make_set([dataclasses.replace(p, context=walker)], "synthetic", DT), f)
    assert extract_main(["--source", "canonical", "--root", str(f), "--window", "4",
                         "--context", "--out", str(out)]) == 0
    q = load_set(out).pairs[0]
    assert q.meta["time_offset_s"] == pytest.approx(1.3)  # the first sample within 25 m
    np.testing.assert_allclose(q.veh_x, 35.0 - 8.0 * (1.3 + q.t), atol=1e-6)
    c = q.context
    assert c is not None and len(c) == len(q) == 41
    np.testing.assert_allclose(c.t, q.t, atol=1e-9)  # re-based: 0 .. 4 s
    np.testing.assert_allclose(c.x, -5.0 + 1.2 * (1.3 + c.t), atol=1e-6)  # where it was then
    assert extract_main(["--source", "canonical", "--root", str(f), "--window", "4",
                         "--out", str(tmp_path / "plain.csv")]) == 0
    assert load_set(tmp_path / "plain.csv").pairs[0].context is None  # without --context: v1


def test_a_context_track_needs_an_integer_id() -> None:
    clip = _clip()
    clip.others.append(_walk("ped", 9, 0, 100, 1.0, 1.0, 0.0, 0.0)._replace(track_id="a9"))
    with pytest.raises(ValueError, match=r"context: ped track 'a9': .* must be an integer"):
        extract_pairs([clip], context=True)
    assert len(extract_pairs([clip]).set) == 1  # without context the id is never written


# --------------------------------------------------------------------------- real DUT data

# sha256 of the 89-pair DUT set (--per-vehicle 0) as the extraction wrote it before context
# existed (commit 214d668, the branch point of issue 31), on ../shared/data/dut
DUT_V1_SHA256 = {"csv": "d681a124d7118a966535e8fb8ccad45f9f4463f903d2e96e70b90ca5789d4f08",
                 "meta": "07a4b0f2e87cea20d7e4735ff055c14f9e6b08c0f33d2a2a371d53eb17dbc4a0"}


@pytest.fixture(scope="module")
def dut_sets(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    d = tmp_path_factory.mktemp("dut")
    for name, extra in (("plain", []), ("ctx", ["--context"])):
        assert extract_main(["--source", "dut", "--per-vehicle", "0", *extra,
                             "--out", str(d / f"{name}.csv")]) == 0
    return d


@needs_dut
def test_dut_context_leaves_the_v1_files_as_they_were(dut_sets: Path) -> None:
    plain, ctx = dut_sets / "plain.csv", dut_sets / "ctx.csv"
    assert hashlib.sha256(plain.read_bytes()).hexdigest() == DUT_V1_SHA256["csv"]
    assert hashlib.sha256(meta_path(plain).read_bytes()).hexdigest() == DUT_V1_SHA256["meta"]
    assert plain.read_bytes() == ctx.read_bytes()  # the main CSV is the same
    assert not context_path(plain).exists()
    assert '"format_version": 1' in meta_path(plain).read_text()
    assert all(p.context is None for p in load_set(plain))


@needs_dut
def test_dut_context_agrees_with_the_clip(dut_sets: Path) -> None:
    s = load_set(dut_sets / "ctx.csv")
    clips = {c.clip: c for c in dut.load_clips(DUT_ROOT)}
    seen_parked = False
    for p in s.pairs:
        c = p.context
        assert c is not None
        clip = clips[p.meta["clip"]]
        k0 = int(round(p.meta["time_offset_s"] / s.dt))
        k = np.arange(k0, k0 + len(p))
        expect = {(tr.kind, tr.track_id) for tr in (*clip.peds, *clip.vehs, *clip.others)
                  if np.isin(tr.k, k).any()}
        expect -= {("ped", p.meta["ped_track_id"]), ("veh", p.meta["veh_track_id"])}
        assert {(kind, tid) for kind, tid, _ in c.tracks()} == expect
        # every other road user within 10 m of the pedestrian, recounted from the context
        # in the crossing frame, gives the count the extraction made in the site frame
        i = np.round(c.t / s.dt).astype(int)
        near = np.hypot(c.x - p.ped_x[i], c.y - p.ped_y[i]) <= 10.0
        assert np.bincount(i[near], minlength=len(p)).max() == p.meta["n_others_within_10m"]
        # every context track is where the clip has that road user, mapped by the pair's own
        # frame, at the clip's samples inside the pair's span and only there
        tracks = {(tr.kind, tr.track_id): tr for tr in (*clip.peds, *clip.vehs, *clip.others)}
        own = tracks[("ped", p.meta["ped_track_id"])]
        fmap = clip.frame_for(tracks[("veh", p.meta["veh_track_id"])], own)[0]
        inside = (own.k >= k0) & (own.k <= k[-1])  # the frame is the pair's: its pedestrian fits
        np.testing.assert_allclose(np.c_[p.ped_x, p.ped_y],
                                   np.c_[fmap.positions(own.x[inside], own.y[inside])], atol=1e-6)
        for kind, tid, rows in c.tracks():
            tr = tracks[(kind, tid)]
            inside = (tr.k >= k0) & (tr.k <= k[-1])
            np.testing.assert_array_equal(k0 + i[rows], tr.k[inside])
            x, y = fmap.positions(tr.x[inside], tr.y[inside])
            np.testing.assert_allclose(np.c_[c.x[rows], c.y[rows]], np.c_[x, y], atol=1e-6)
            np.testing.assert_allclose(c.speed[rows], tr.speed[inside], atol=1e-6)
            dh = c.heading[rows] - fmap.headings(tr.heading[inside])
            np.testing.assert_allclose(np.cos(dh), 1.0, atol=1e-9)  # same direction, wrapped
            seen_parked |= kind == "veh" and tr.speed.max() < 0.5
    assert seen_parked  # a parked car is an obstacle: it is in the context too


@needs_dut
def test_dut_set_with_context_re_extracts_to_the_same_bytes(dut_sets: Path) -> None:
    ctx, again = dut_sets / "ctx.csv", dut_sets / "again.csv"
    assert extract_main(["--source", "canonical", "--root", str(ctx), "--context",
                         "--out", str(again)]) == 0
    assert again.read_bytes() == ctx.read_bytes()
    assert context_path(again).read_bytes() == context_path(ctx).read_bytes()
