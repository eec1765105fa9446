"""The synthetic pedestrian in the lane (``--context-obstacles``, issue 31): where it walks and
stands, how often the empty-road episodes get one, and that a run without it draws as before."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import pair_meta, synthetic_pair, tiny_config

from data.canonical.context import KIND_PED, ContextTracks
from data.canonical.load import make_set, write_set
from pedmujoco.sim.batch import BatchSim
from pedmujoco.sim.config import draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.geometry import SiteGeometry
from training.runfolder.context_starts import episode_start
from training.runfolder.lane_obstacle import DWELL_MAX_S, SPEED_RANGE, X_RANGE, lane_obstacle
from training.runfolder.site import training_site
from training.sac.launch import train
from training.settings.config import TrainConfig

DT = 0.1  # s


@pytest.fixture(scope="module")
def v2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six 2 s pairs, each with one context pedestrian walking along the far pavement."""
    out = []
    for k in range(6):
        p = synthetic_pair(f"p{k}", 21, DT, 15.0 + k, 6.0, 0.0, 0.0, -4.0, 1.3,
                           meta=pair_meta("c0", k, 100 + k))
        t = np.round(p.t, 9)
        c = ContextTracks(track_id=np.full(len(t), 500 + k), kind=np.full(len(t), KIND_PED), t=t,
                          x=1.3 * t - 10.0, y=np.full(len(t), 4.0), speed=np.full(len(t), 1.3),
                          heading=np.zeros(len(t)))
        out.append(dataclasses.replace(p, context=c))
    path = tmp_path_factory.mktemp("v2") / "crowd.csv"
    write_set(make_set(out, "synthetic", DT), path)
    return path


def test_the_pedestrian_walks_across_at_its_pace_and_stands_only_in_the_lane() -> None:
    """40 s of 200 drawn pedestrians: each crosses from 1 m beyond one kerb to 1 m beyond the
    other on one line, never back, walking the 5.5 m at 0.5-1.5 m/s, and the only stop on
    the way is in the lane, for at most 12 s; most stand there for seconds."""
    g = SiteGeometry()
    across = g.kerb_far_y - g.kerb_near_y + 2.0  # m
    stood = 0
    for seed in range(200):
        r = lane_obstacle(np.random.default_rng(seed), DT, 401, g)
        x, y = r.pos[:, 0, 0], r.pos[:, 0, 1]
        assert r.valid.all() and np.all(x == x[0]) and X_RANGE[0] <= x[0] <= X_RANGE[1]
        assert abs(y[-1] - y[0]) == pytest.approx(across) and abs(y[0]) == pytest.approx(across / 2)
        dy = np.diff(y) * np.sign(y[-1] - y[0])  # m per step, along the way across
        assert np.all(dy >= 0.0)
        walk_s = np.count_nonzero(dy) * DT
        # (part-steps at stepping off, stopping, going on and arriving)
        assert across / SPEED_RANGE[1] - 1e-9 <= walk_s <= across / SPEED_RANGE[0] + 4 * DT
        between = (y[1:] != y[0]) & (y[1:] != y[-1])  # off the kerb, not yet across
        standing = between & (dy == 0.0)
        ys = y[1:][standing]
        assert np.all((ys >= g.lane_near_y) & (ys <= g.lane_far_y))
        assert standing.sum() * DT <= DWELL_MAX_S + 1e-9
        stood += standing.sum() * DT > 2.0
    assert stood > 100  # the dwell is uniform on [0, 12] s


def test_the_share_of_empty_road_episodes_with_an_obstacle_is_the_setting(v2: Path) -> None:
    """context_share 0.5, context_obstacles 0.4: of 3000 seeded episodes about 0.5 x 0.4 start
    with the lone synthetic pedestrian, 0.5 from a segment (its track), the rest empty."""
    site = training_site(TrainConfig(data=str(v2), context_k=2, context_share=0.5, context_obstacles=0.4))
    v = get_variant("VMC")
    n, lone, seg = 3000, 0, 0
    for s in range(n):
        d, ctx = episode_start(np.random.default_rng(s), site.sampler, v, site.sim_cfg.max_steps,
                               site.context)
        if ctx is None:
            continue
        synthetic = ctx.n_tracks == 1 and np.ptp(ctx.pos[:, 0, 0]) == 0.0 and abs(ctx.pos[0, 0, 1]) > 2.0
        lone += synthetic
        seg += not synthetic
        assert d.context_noise_z is not None and d.context_noise_z.shape[1] == ctx.n_peds
    for got, p in ((lone, 0.2), (seg, 0.5)):
        assert abs(got / n - p) <= 4 * np.sqrt(p * (1 - p) / n), (got, p)


def test_without_obstacles_a_run_with_context_draws_what_it_drew_before(v2: Path) -> None:
    """context_obstacles 0 draws nothing more: the generator is where it was after each start."""
    site = training_site(TrainConfig(data=str(v2), context_k=2, context_share=0.3))
    v = get_variant("VMC")
    empty = 0
    for seed in range(30):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        d, ctx = episode_start(a, site.sampler, v, site.sim_cfg.max_steps, site.context)
        if b.random() < 0.3:
            continue  # a segment start: tested in tests/test_context_training.py
        old = draw_episode(b, site.sampler, site.sim_cfg.max_steps)
        assert ctx is None and d.start == old.start
        np.testing.assert_array_equal(d.noise_z, old.noise_z)
        assert a.random() == b.random()  # the same stream on from there
        empty += 1
    assert empty > 10


def test_the_setting_is_checked_saved_with_context_only_and_an_older_run_loads_with_none(
        v2: Path) -> None:
    with pytest.raises(ValueError, match="context_obstacles .* needs context_k > 0"):
        TrainConfig(context_obstacles=0.2)
    with pytest.raises(ValueError, match=r"context_obstacles .* must be in \[0, 1\]"):
        TrainConfig(data=str(v2), context_k=1, context_obstacles=1.5)
    assert "context_obstacles" not in TrainConfig().to_dict()
    d = TrainConfig(data=str(v2), context_k=2, context_obstacles=0.25).to_dict()
    assert d["context_obstacles"] == 0.25
    del d["context_obstacles"]  # a run with context saved before the setting existed
    assert TrainConfig.from_dict(d).context_obstacles == 0.0


def test_a_run_with_obstacles_trains_and_its_driver_meets_them(v2: Path, tmp_path: Path) -> None:
    """A tiny run whose every episode is an empty-road one with the pedestrian in the lane:
    it trains and records the setting, a site rebuilt from the saved settings gives an
    episode the pedestrian, in the lane at some step, and the simulator holds it where its
    replay puts it."""
    run = train(tiny_config(steps=96, data=str(v2), context_k=2, context_share=0.0, context_obstacles=1.0),
                tmp_path / "run")
    settings = json.loads((run / "config.json").read_text())["settings"]
    assert settings["context_obstacles"] == 1.0
    site = training_site(TrainConfig.from_dict(settings))
    v = get_variant(settings["variant"])
    d, ctx = episode_start(np.random.default_rng(5), site.sampler, v, site.sim_cfg.max_steps, site.context)
    assert ctx is not None and ctx.n_tracks == 1
    sim = BatchSim(1, v, site.sim_cfg)
    sim.reset_one(0, d, ctx)
    g = site.sim_cfg.geometry
    in_lane = (ctx.pos[:, 0, 1] >= g.lane_near_y) & (ctx.pos[:, 0, 1] <= g.lane_far_y)
    assert in_lane.any()
    assert sim.context is not None and sim.context.x[0, 0, 0] == ctx.pos[0, 0, 0]


# --------------------------------------------------------------------------- trained drivers

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize("gap,speed", [(8.0, 6.0), (15.0, 4.0), (25.0, 2.0)])
def test_a_trained_driver_stops_for_a_pedestrian_standing_in_its_lane_once_it_has_met_one(
        gap: float, speed: float) -> None:
    """Issue 31's must-hold on converged drivers (bench/context_stop.py): a context pedestrian
    stands on the lane centre ``gap`` m ahead, with room to stop from ``speed``. The DUT
    context run trained with ``--context-obstacles 0.5`` stops short of it, at rest, in every
    episode, and drives on past the same spot when nobody stands there (so it is not braking
    everywhere); the study's context run, trained on DUT's crowd alone, hits it every time, the
    hit counted (which is why the option exists)."""
    import sys

    sys.path.insert(0, str(MODELS.parent / "bench"))
    import context_stop

    from training.loader import load_run

    taught = load_run(MODELS / "dut_context_obstacles" / "VMC")
    w = context_stop.cell(taught, gap, speed, 4, with_body=True)
    assert w["hit"] == 0.0 and w["stopped"] == 1.0 and w["speed_mps"] == 0.0
    assert context_stop.cell(taught, gap, speed, 4, with_body=False)["closest_m"] < -5.0  # drove on
    untaught = load_run(MODELS / "dut_context" / "VMC")
    assert context_stop.cell(untaught, gap, speed, 4, with_body=True)["hit"] == 1.0
