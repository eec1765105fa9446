"""Training, fitting and evaluation on the data's scenes (issue 31, deliverable 3): episodes
started from data segments with their context road users replayed, mixed with KDE starts on
an empty road; runs without context (context_k 0) exactly as before."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import standing_context_pairs, tiny_config

from data.canonical.context import KIND_PED, ContextTracks
from data.canonical.load import load_set, make_set, write_set
from fitting.evaluation.models import EvaluationError, model_specs
from fitting.evaluation.objective import Objective
from fitting.evaluation.report import evaluate
from fitting.evaluation.rollout import full_segments, rollout
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, draw_episode
from pedmujoco.task.variants import get_variant
from training.loader import load_run
from training.runfolder.context_starts import episode_start
from training.runfolder.run_dir import RunError
from training.runfolder.site import training_site
from training.sac.launch import start_run, train
from training.settings.config import TrainConfig

GAP = 1.75  # m, from the vehicle's front bumper to the standing context pedestrian at the start
L_HALF = 2.25  # m, half the vehicle's length (AgentDims)


def _pairs() -> list:
    """12 pairs of 2 s (one segment each): a vehicle at 5-10 m/s, 12-25 m out; its own
    pedestrian 3-5 m behind the near kerb; one context pedestrian standing on the lane centre
    ``GAP`` m ahead of the vehicle's bumper, where no vehicle at those speeds can stop."""
    return standing_context_pairs(12, 0, GAP, (5.0, 10.0), (12.0, 25.0), (-4.0, 4.0), (-5.0, -3.0))


@pytest.fixture(scope="module")
def v2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("v2") / "crowd.csv"
    write_set(make_set(_pairs(), "synthetic", 0.1), path)
    return path


@pytest.fixture(scope="module")
def v1(tmp_path_factory: pytest.TempPathFactory, v2: Path) -> Path:
    path = tmp_path_factory.mktemp("v1") / "plain.csv"
    write_set(load_set(v2, context=False), path)
    return path


@pytest.fixture(scope="module")
def context_run(tmp_path_factory: pytest.TempPathFactory, v2: Path) -> Path:
    """A tiny VMC run with context_k 2 on the v2 set, every episode from a segment."""
    return train(tiny_config(steps=96, data=str(v2), context_k=2, context_share=1.0),
                 tmp_path_factory.mktemp("runs") / "ctx")


def _weights(run: Path) -> list[np.ndarray]:
    pol = load_run(run)
    return [t.detach().numpy().copy() for a in ("pedestrian", "vehicle")
            for t in pol.models[a].policy.state_dict().values()]


# --------------------------------------------------------------------------- K = 0: as before


def test_without_context_the_settings_and_the_weights_are_those_of_before(tmp_path: Path, v2: Path,
                                                                          v1: Path) -> None:
    """The new settings at their defaults change nothing: the same weights with and without
    them given, config.json without them, a saved run without them loads with K = 0; and a
    run without context on the v2 set trains as on the same set without its context."""
    a = train(tiny_config(steps=160, data=str(v2)), tmp_path / "a")
    b = train(tiny_config(steps=160, data=str(v2), context_k=0, context_share=0.5), tmp_path / "b")
    c = train(tiny_config(steps=160, data=str(v1)), tmp_path / "c")
    for other in (b, c):
        for x, y in zip(_weights(a), _weights(other), strict=True):
            np.testing.assert_array_equal(x, y)
    d = json.loads((a / "config.json").read_text())
    assert "context_k" not in d["settings"] and "context_share" not in d["settings"]
    assert "context_k" not in d["sim"]
    assert TrainConfig.from_dict(d["settings"]).context_k == 0
    assert "context_collision_rate" not in (a / "progress.csv").read_text()


def test_without_context_an_episode_draws_what_it_drew_before(v2: Path) -> None:
    site = training_site(TrainConfig(data=str(v2)))
    assert site.context is None and site.sim_cfg.context_k == 0
    v = get_variant("VMC")
    for seed in range(20):
        d, ctx = episode_start(np.random.default_rng(seed), site.sampler, v, site.sim_cfg.max_steps, None)
        old = draw_episode(np.random.default_rng(seed), site.sampler, site.sim_cfg.max_steps)
        assert ctx is None and d.start == old.start and d.individual == old.individual
        np.testing.assert_array_equal(d.noise_z, old.noise_z)


def test_settings_are_checked_and_a_set_without_context_refused_by_name(v1: Path) -> None:
    with pytest.raises(ValueError, match="context_k .* needs --data"):
        TrainConfig(context_k=2)
    with pytest.raises(ValueError, match="context_share .* needs context_k > 0"):
        TrainConfig(context_share=0.3)
    with pytest.raises(ValueError, match=r"context_share .* must be in \[0, 1\]"):
        TrainConfig(data="x.csv", context_k=1, context_share=1.5)
    with pytest.raises(RunError, match=f"--data {v1}: has no context tracks"):
        training_site(TrainConfig(data=str(v1), context_k=2))


# --------------------------------------------------------------------------- K > 0: the data's scenes


def test_the_share_of_context_started_episodes_is_the_setting(v2: Path) -> None:
    """Over 3000 seeded resets the share started from a segment is within 4 binomial sd of
    ``context_share``; 0 and 1 give none and all."""
    v = get_variant("VMC")
    for share in (0.0, 0.3, 1.0):
        site = training_site(TrainConfig(data=str(v2), context_k=2, context_share=share))
        n = 3000
        hits = sum(episode_start(np.random.default_rng(s), site.sampler, v, site.sim_cfg.max_steps,
                                 site.context)[1] is not None for s in range(n))
        sd = np.sqrt(share * (1 - share) / n)
        assert abs(hits / n - share) <= 4 * sd + 1e-12, (share, hits)


def test_an_episode_from_a_segment_replays_its_context_and_counts_the_hit(v2: Path) -> None:
    """The context pedestrian stands where its log puts it at every step, and the vehicle,
    driving on at constant speed, hits it in the step its bumper reaches it."""
    site = training_site(TrainConfig(data=str(v2), context_k=2, context_share=1.0))
    v = get_variant("VMC")
    sim = BatchSim(1, v, site.sim_cfg)
    d, ctx = episode_start(np.random.default_rng(3), site.sampler, v, site.sim_cfg.max_steps, site.context)
    assert ctx is not None
    pair = next(p for p in load_set(v2).pairs if abs(p.veh_x[0] - d.start.veh_x) < 1e-9)
    logged_x = pair.context.x  # type: ignore[union-attr]
    sim.reset_one(0, d, ctx)
    assert d.context_noise_z is not None and d.context_noise_z.shape[1] == 1  # VMC perceives it noisily
    hit_step = None
    for k in range(1, 21):
        x_before = float(sim.veh.x[0])
        info = sim.step(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0]]))  # stand; no acceleration
        s = int(sim.steps[0])
        assert sim.context is not None
        assert sim.context.x[0, s, 0] == pytest.approx(logged_x[s]) and sim.context.y[0, s, 0] == 0.0
        if info.context_collided is not None and info.context_collided[0]:
            hit_step = k
            # the bumper (minus the capsule's radius) has reached the logged position this step
            assert sim.veh.x[0] - L_HALF - 0.25 <= logged_x[s] + 1e-6 < x_before - L_HALF - 0.25
            break
    assert hit_step is not None and sim.ended[0] and not sim.collided[0]
    assert sim.context.collided[0]


def test_training_counts_the_context_collisions(context_run: Path) -> None:
    """Every training and evaluation episode of the tiny run starts in front of a standing
    pedestrian it cannot stop for: all end by a context collision, none by the main one."""
    d = json.loads((context_run / "config.json").read_text())
    assert d["settings"]["context_k"] == 2 and d["settings"]["context_share"] == 1.0
    assert d["sim"]["context_k"] == 2 and d["data"]["context_segments"] == 12
    rows = (context_run / "progress.csv").read_text().splitlines()
    head = rows[0].split(",")
    last = dict(zip(head, rows[-1].split(","), strict=True))
    assert float(last["context_collision_rate"]) == 1.0 and float(last["collision_rate"]) == 0.0
    pol = load_run(context_run)  # the driver's observation is wider by the 2 slots
    assert pol.sim_config.context_k == 2


# --------------------------------------------------------------------------- fitting and evaluation


def test_rollouts_of_a_run_with_context_replay_each_pairs_own_context(context_run: Path, v2: Path) -> None:
    pol = load_run(context_run)
    data = load_set(v2)
    torch.manual_seed(0)
    r = rollout(pol, "VMC", Population.midpoint(), full_segments(data), repeats=2, seed=1, data=data)
    assert r.context_collided is not None and r.context_collided.all() and not r.collided.any()
    # The vehicle stops where it hit the pair's own context pedestrian (frozen), not elsewhere.
    for m in range(r.n):
        pair = data.pairs[r.segment[m]]
        x_end = r.states.veh_x[m][np.isfinite(r.states.veh_x[m])][-1]
        assert x_end - L_HALF - 0.25 <= pair.context.x[0] + 1e-6  # type: ignore[union-attr]
        assert x_end - L_HALF - 0.25 >= pair.context.x[0] - 1.5  # type: ignore[union-attr]
    obj = Objective(pol, data, repeats=2, seed=1)  # the fitting objective: the same segments
    res = obj.details(Population.midpoint())
    assert res.rollouts.context_collided is not None and res.rollouts.context_collided.all()


def test_evaluate_reports_the_context_collisions_and_refuses_a_set_without_context(
        context_run: Path, v2: Path, v1: Path, tmp_path: Path) -> None:
    data = load_set(v2)
    specs = model_specs(data, [("VMC", str(context_run))], {})
    doc = evaluate(data, specs, tmp_path / "eval", repeats=2, make_figures=False, data_path=str(v2))
    assert doc["models"]["VMC"]["details"]["context_collision_share"] == 1.0
    assert "| context collision |" in (tmp_path / "eval" / "table.md").read_text()
    with pytest.raises(EvaluationError, match="has no context tracks"):
        model_specs(load_set(v1), [("VMC", str(context_run))], {})


def test_a_run_with_context_refuses_to_start_on_a_set_without(tmp_path: Path, v1: Path) -> None:
    with pytest.raises(RunError, match="has no context tracks"):
        start_run(tiny_config(steps=96, data=str(v1), context_k=2), tmp_path / "r")
    assert not (tmp_path / "r").exists()


def test_a_resumed_run_with_context_is_the_uninterrupted_one(tmp_path: Path, v2: Path) -> None:
    """The replays, the bank and the start choice survive a checkpoint: 96 steps, resumed to
    192, give the weights of 192 steps at once."""
    from training.sac.launch import resume_run

    cfg = dict(data=str(v2), context_k=2, context_share=0.5)
    whole = train(tiny_config(steps=192, **cfg), tmp_path / "whole")
    part = train(tiny_config(steps=96, **cfg), tmp_path / "part")
    resume_run(part, {"steps": 192}).run()
    for x, y in zip(_weights(whole), _weights(part), strict=True):
        np.testing.assert_array_equal(x, y)


def test_reserving_the_context_storage_changes_no_rollout(context_run: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """rollout reserves the largest replay's storage at once; grown per episode instead, the
    rollouts are the same to the bit."""
    from pedmujoco.sim.context import ContextBank

    pairs = []
    for k, p in enumerate(_pairs()):  # 0, 1 or 2 more pedestrians standing on the pavement
        c = p.context
        n, extra = len(p.t), k % 3
        ids = np.r_[c.track_id, np.repeat(600 + np.arange(extra), n)]
        more = lambda a, v, m=extra * n: np.r_[a, np.full(m, v)]  # noqa: E731
        pairs.append(dataclasses.replace(p, context=ContextTracks(
            ids, more(c.kind, KIND_PED), np.r_[c.t, np.tile(c.t, extra)], more(c.x, 3.0), more(c.y, -6.0),
            more(c.speed, 0.0), more(c.heading, 0.0))))
    pol, data = load_run(context_run), make_set(pairs, "synthetic", 0.1)
    segs = full_segments(data)
    a = rollout(pol, "VMC", Population.midpoint(), segs, repeats=2, seed=4, data=data)
    monkeypatch.setattr(ContextBank, "reserve", lambda self, m, mp: None)
    b = rollout(pol, "VMC", Population.midpoint(), segs, repeats=2, seed=4, data=data)
    for name in ("ped_x", "ped_y", "veh_x", "veh_speed"):
        np.testing.assert_array_equal(getattr(a.states, name), getattr(b.states, name))
    np.testing.assert_array_equal(a.context_collided, b.context_collided)


def test_a_run_with_context_refuses_a_scene_without_context_bodies() -> None:
    """The trap the trainer fell into: a scene built without the context bodies would let the
    vehicle drive through every replayed road user; the bank refuses it."""
    import dataclasses as dc

    from pedmujoco.sim.batch import SimConfig
    from pedmujoco.world.scene import CrossingScene

    cfg = dc.replace(SimConfig(), context_k=2)
    with pytest.raises(ValueError, match="needs a scene with context bodies"):
        BatchSim(1, get_variant("VMC"), cfg, CrossingScene(cfg.geometry, cfg.dims))


def test_the_export_of_a_run_with_context_takes_the_drivers_context_slots(context_run: Path,
                                                                        tmp_path: Path) -> None:
    """The exported driver reads its K slots too and acts as the loaded run does."""
    import warnings

    from training.export import export_run

    out = export_run(context_run, tmp_path / "exported")
    side = json.loads((out / "vehicle.json").read_text())
    names = [f["name"] for f in side["observation"]]
    assert names[-1].startswith("ctx2_") and {f["kind"] for f in side["observation"]
                                               if f["name"].startswith("ctx")} == {"context"}
    pol = load_run(context_run)
    obs = np.random.default_rng(0).uniform(0, 1, (16, len(names))).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        got = torch.jit.load(str(out / "vehicle.pt"))(torch.from_numpy(obs)).detach().numpy()
    want = pol.act(np.zeros((16, len(pol.features("pedestrian"))), np.float32), obs)[1]
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


@pytest.mark.parametrize("gap, speed, seed", [(15.0, 5.0, 0), (15.0, 5.0, 1), (1.0, 8.0, 0)])
def test_a_context_pedestrian_standing_in_the_lane_stops_the_trained_driver_or_is_hit(
        context_run: Path, gap: float, speed: float, seed: int) -> None:
    """Issue 31's must-hold on a trained run with context: a pedestrian stands on the lane
    centre ``gap`` m ahead of the driver's bumper. Either the vehicle's mean speed past the
    body is zero (it never gets past it) or it collides, and then the collision is counted
    as the pedestrian's is: the context flag, the -40 term once, the episode ended. At 1 m
    and 8 m/s no driver stops (5 m/s² needs 6.4 m): the hit must be counted. What cannot
    happen is the bumper getting through the body (the bug of a scene without context
    bodies, where every replayed road user was driven through)."""
    from pedmujoco.envs.episode import run_episode
    from pedmujoco.world.context import ContextReplay
    from pedmujoco.world.start_states import StartState

    pol = load_run(context_run)
    cfg = pol.sim_config
    t_steps = cfg.max_steps + 1
    body_x, r = 5.0, 0.25  # m, the body's position and radius
    pos = np.tile(np.array([[[body_x, 0.0]]]), (t_steps, 1, 1))
    crowd = ContextReplay.make([KIND_PED], pos, cfg.dt, np.ones((t_steps, 1), dtype=bool))
    start = StartState(ped_x=-15.0, ped_y=-6.0, ped_speed=0.0, ped_heading=0.0,
                       veh_x=body_x + r + L_HALF + gap, veh_speed=speed)
    tr = run_episode(pol, seed=seed, start_state=start, population=Population.midpoint(), config=cfg,
                     context=crowd)
    front = np.asarray(tr.states["veh_x"]) - L_HALF  # m, the front bumper per state
    past = front < body_x - r  # the bumper beyond the body's near side
    hit = tr.outcome["context_collision"]
    if hit:
        assert tr.veh_terms["collision"][-1] == -40.0 and not tr.outcome["collision"]
        assert tr.veh_terms["collision"][:-1].sum() == 0.0
    else:
        assert not past.any() or np.asarray(tr.states["veh_speed"])[past].mean() == 0.0
    if gap < 6.4:
        assert hit
    assert not (front < body_x - r - 0.5).any()  # it never got through the body
