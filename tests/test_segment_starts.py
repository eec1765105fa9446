"""Training covers the states fitting starts from (issue 15): the start-state KDE over every
2 s segment start, and the training site's use of it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_pair

from data.canonical.load import make_set, write_set
from data.derived.kde import StartStateKDE
from data.derived.splits import segments
from training.runfolder.site import SEGMENT_S, training_site
from training.settings.config import TrainConfig


def braking_set():  # type: ignore[no-untyped-def]
    """Vehicles braking from 8-10 m/s at 1.5 m/s^2 over 6 s: at the 4 s segment start they are
    slower (2-4 m/s) and nearer than any pair's t = 0 state."""
    r = np.random.default_rng(5).uniform(size=(20, 5))
    pairs = [synthetic_pair(f"p{i}", n=61, veh_x0=25.0 + 5 * a, veh_v0=8.0 + 2 * b, veh_a=-1.5,
                            ped_x0=-2.0 + 2 * c, ped_y0=-6.0 + 1.5 * d, ped_v=1.1 + 0.4 * e)
             for i, (a, b, c, d, e) in enumerate(r)]
    return make_set(pairs, "synthetic", 0.1)


def test_the_kde_is_fitted_on_every_segment_start() -> None:
    s = braking_set()
    kde = StartStateKDE.from_segment_starts(s, 2.0)
    segs = segments(s, 2.0)
    assert len(kde.data) == len(segs) == 3 * len(s)
    expected = np.array([[getattr(g.start_state(), f) for f in kde.features] for g in segs])
    np.testing.assert_array_equal(kde.data, expected)
    # Physical: the starts 4 s in (vehicle below 5 m/s) are a third of what training samples;
    # a KDE of the t = 0 states alone almost never starts there.
    rng = np.random.default_rng(0)
    slow = np.mean([st.veh_speed < 5.0 for st in kde.sample_n(rng, 3000)])
    slow_t0 = np.mean([st.veh_speed < 5.0 for st in StartStateKDE.from_set(s).sample_n(rng, 3000)])
    assert 0.25 < slow < 0.42 and slow_t0 < 0.01


def test_training_with_data_starts_from_the_segment_starts(tmp_path: Path) -> None:
    s = braking_set()
    write_set(s, tmp_path / "s.csv")
    site = training_site(TrainConfig(data=str(tmp_path / "s.csv")))
    assert isinstance(site.sampler, StartStateKDE)
    assert len(site.sampler.data) == len(segments(s, SEGMENT_S))
    # The initial speed sd is the data's speed variability, not the constant.
    veh = np.concatenate([p.veh_speed for p in s.pairs])
    assert site.sim_cfg.veh_speed_belief_sd == pytest.approx(np.std(veh, ddof=1), rel=1e-6)  # CSV rounding
