"""Split helpers: folds over pairs and over the 2 s fitting segments."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_pair, synthetic_set

from data.derived.splits import kfold_pairs, kfold_segments, segments


def test_kfold_pairs_partition_and_seed() -> None:
    pairs = [synthetic_pair(f"p{i}") for i in range(10)]
    folds = kfold_pairs(pairs, k=3, seed=0)
    tests = [[p.pair_id for p in f.test] for f in folds]
    assert sorted(sum(tests, [])) == sorted(p.pair_id for p in pairs)  # each once
    assert sorted(len(t) for t in tests) == [3, 3, 4]
    for f in folds:
        assert not {p.pair_id for p in f.train} & {p.pair_id for p in f.test}
        assert len(f.train) + len(f.test) == 10
    again = [[p.pair_id for p in f.test] for f in kfold_pairs(pairs, 3, seed=0)]
    other = [[p.pair_id for p in f.test] for f in kfold_pairs(pairs, 3, seed=1)]
    assert again == tests and other != tests
    with pytest.raises(ValueError):
        kfold_pairs(pairs[:2], k=3)


def test_segments_cover_a_6s_pair_in_three_2s_pieces() -> None:
    p = synthetic_pair(n=61, veh_a=-1.5)
    segs = segments([p], length_s=2.0)
    assert [s.start for s in segs] == [0, 20, 40]
    assert all(s.n_steps == 20 for s in segs)
    np.testing.assert_array_equal(segs[1].veh_x, p.veh_x[20:41])
    assert segs[0].veh_x[-1] == segs[1].veh_x[0]  # shared boundary sample
    st = segs[2].start_state()
    assert st.veh_speed == pytest.approx(p.veh_speed[40])
    assert st.veh_accel == pytest.approx(-1.5)
    assert len(segments([synthetic_pair(n=60)])) == 2  # 5.9 s: the short tail is dropped


def test_kfold_segments_grouped_by_pair() -> None:
    segs = segments(synthetic_set(6), 2.0)
    folds = kfold_segments(segs, k=3, seed=0)
    seen = []
    for f in folds:
        tr, te = {s.pair_id for s in f.train}, {s.pair_id for s in f.test}
        assert not tr & te
        seen += [(s.pair_id, s.start) for s in f.test]
    assert sorted(seen) == sorted((s.pair_id, s.start) for s in segs)
    loose = kfold_segments(segs, k=3, seed=0, group_by_pair=False)
    assert sum(len(f.test) for f in loose) == len(segs)
