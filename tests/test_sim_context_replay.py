"""Logged context tracks onto the simulator's grid (``pedmujoco.world.context``): on the canonical
0.1 s grid the samples themselves, linear in between on a finer grid, a track absent before its
log starts, after it ends and in a long gap; the kind codes are the data format's."""

from __future__ import annotations

import numpy as np
import pytest

from data.canonical.context import KINDS, ContextTracks
from pedmujoco.world.context import CONTEXT_MAX_GAP_S, KIND_PED, KIND_VEH, ContextReplay, replay_from_samples


def _tracks() -> ContextTracks:
    """A pedestrian walking along +y at 1 m/s from t = 0.3 s to 1.0 s; a vehicle parked from
    t = 0 to 0.2 s and again from 1.5 s to 2.0 s (a 1.3 s gap, longer than the 1 s allowed)."""
    tp = np.round(np.arange(3, 11) * 0.1, 6)
    tv = np.round(np.r_[np.arange(0, 3), np.arange(15, 21)] * 0.1, 6)
    t = np.r_[tp, tv]
    kind = np.r_[np.zeros(len(tp)), np.ones(len(tv))].astype(np.int8)
    tid = np.r_[np.full(len(tp), 7), np.full(len(tv), 7)]  # the same id, another kind
    x = np.r_[np.full(len(tp), 2.0), np.full(len(tv), -4.0)]
    y = np.r_[tp - 0.3 - 2.0, np.full(len(tv), 1.0)]
    speed = np.r_[np.ones(len(tp)), np.zeros(len(tv))]
    heading = np.r_[np.full(len(tp), np.pi / 2), np.full(len(tv), np.pi)]
    return ContextTracks(tid, kind, t, x, y, speed, heading)


def _replay(c: ContextTracks, dt: float, n: int) -> ContextReplay:
    return replay_from_samples(c.track_id, c.kind, c.t, c.x, c.y, c.speed, c.heading, dt, n)


def test_kind_codes_are_the_data_formats() -> None:
    assert KINDS[KIND_PED] == "ped" and KINDS[KIND_VEH] == "veh"


def test_on_the_canonical_grid_the_replay_is_the_samples() -> None:
    c = _tracks()
    r = _replay(c, 0.1, 25)
    assert r.kind.tolist() == [KIND_PED, KIND_VEH]
    assert r.valid[:, 0].tolist() == [k in range(3, 11) for k in range(25)]
    np.testing.assert_allclose(r.pos[3:11, 0, 1], c.y[:8], atol=1e-12)
    np.testing.assert_allclose(r.vel[5, 0], [0.0, 1.0], atol=1e-12)  # from speed and heading
    assert r.heading[0, 1] == pytest.approx(np.pi)


def test_a_track_vanishes_where_its_log_ends_and_in_a_long_gap() -> None:
    r = _replay(_tracks(), 0.1, 25)
    assert 1.3 > CONTEXT_MAX_GAP_S
    assert r.valid[:, 1].tolist() == [k in (0, 1, 2) or 15 <= k <= 20 for k in range(25)]


def test_a_finer_grid_is_interpolated_linearly() -> None:
    r = _replay(_tracks(), 0.05, 50)
    assert r.valid[6:21, 0].all() and not r.valid[5, 0] and not r.valid[21, 0]
    np.testing.assert_allclose(r.pos[7, 0, 1], -2.0 + 0.05, atol=1e-12)  # t = 0.35 s, half way


def test_an_empty_context_and_bad_arrays() -> None:
    e = ContextTracks.empty()
    assert _replay(e, 0.1, 10).n_tracks == 0
    with pytest.raises(ValueError, match="pos must be"):
        ContextReplay.make([0], np.zeros((5, 1)), 0.1)
    with pytest.raises(ValueError, match="kind codes"):
        ContextReplay.make([3], np.zeros((5, 1, 2)), 0.1)
    with pytest.raises(ValueError, match="NaN"):
        ContextReplay.make([0], np.full((5, 1, 2), np.nan), 0.1)
