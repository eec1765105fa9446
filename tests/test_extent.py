"""The scenario's extent (issue 19): derived from a data set's start states, saved with the
run, and the start states, observations and time limit follow it; never a silent truncation.

The data set is the issue's: 60 pairs, vehicles at 12.5-15 m/s starting 3-7 s from the
crossing (veh_x median about 51 m, maximum about 87 m), far outside the paper's 30 m.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import pair_meta, synthetic_pair, tiny_settings, write_pairs

from data.canonical.load import load_set
from data.derived.kde import PhysicalBounds, StartStateKDE
from data.derived.pair_sim import sim_config_for
from data.derived.start_extent import extent_from_states, extent_warning, outside_extent, start_states
from fitting.evaluation.models import policy_extent_warning
from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.sim.batch import SimConfig
from pedmujoco.world.extent import DEFAULT_EXTENT, ScenarioExtent
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState
from training.loader import load_run
from training.sac.launch import start_run
from training.sac.run import main
from training.settings.config import TrainConfig

TINY = tiny_settings(learning_starts=48, eval_every=10_000, log_every=48)


def long_approach_set(path: Path, constant_speed: float | None = None, n_pairs: int = 60) -> Path:
    """The issue's set: vehicles at 12.5-15 m/s (or one speed), times to the crossing about
    N(3.7 s, 1 s) within 2-7 s, which gives the issue's numbers (veh_x median about 51 m,
    maximum about 86 m, a few inside 30 m)."""
    rng = np.random.default_rng(3)
    speeds = rng.uniform(12.5, 15.0, n_pairs)  # m/s
    arrival = np.clip(rng.normal(3.7, 1.0, n_pairs), 2.0, 7.0)  # s to the crossing
    pairs = []
    for k in range(n_pairs):
        v = constant_speed if constant_speed is not None else float(speeds[k])
        x0 = v * arrival[k]  # m
        px, py, pv = rng.uniform(-4.0, 4.0), rng.uniform(-5.0, -2.5), rng.uniform(0.8, 1.6)
        pairs.append(synthetic_pair(f"p{k}", 21, 0.1, x0, v, 0.0, px, py, pv,
                                    meta=pair_meta("c0", k, 100 + k)))
    return write_pairs(path, pairs)


@pytest.fixture(scope="module")
def data_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return long_approach_set(tmp_path_factory.mktemp("extent") / "long.csv")


def data_veh_x(path: Path) -> np.ndarray:
    return np.array([s.veh_x for s in start_states(load_set(path))])


def test_the_set_is_the_issues(data_path: Path) -> None:
    x = data_veh_x(data_path)
    assert 45.0 < np.median(x) < 58.0 and 80.0 < x.max() < 95.0 and 0 < (x <= 30.0).sum() < 10


def test_training_samples_the_data_s_approach_not_a_truncated_one(data_path: Path, tmp_path: Path) -> None:
    """KDE samples of training: median veh_x within 10% of the data's, maximum reaches the data's."""
    tr = start_run(TrainConfig(**TINY, data=str(data_path)), tmp_path / "run")
    x = data_veh_x(data_path)
    rng = np.random.default_rng(0)
    samples = np.array([tr._draw(rng).start.veh_x for _ in range(1500)])  # training's own draws
    assert abs(np.median(samples) - np.median(x)) < 0.1 * np.median(x)
    assert samples.max() >= x.max()
    ext = tr.sim.cfg.extent
    assert ext.approach_length >= x.max() and samples.max() <= ext.approach_length


def test_a_vehicle_at_85_m_is_seen_not_clipped(data_path: Path) -> None:
    """In the derived extent both agents' observations of a vehicle 85 m out lie inside (0, 1);
    in the paper's 30 m extent the same vehicle saturates them (so the test can fail)."""
    extent = extent_from_states(start_states(load_set(data_path)))
    start = StartState(ped_x=-2.0, ped_y=-3.0, ped_speed=1.0, ped_heading=0.0, veh_x=85.0,
                       veh_speed=14.5)
    for cfg, inside in ((SimConfig(extent=extent), True), (SimConfig(), False)):
        # NC: perception is exact, so the pedestrian's estimate is the 85 m (with visual noise
        # eq. (1) gives a pedestrian about 65 m of sd at that distance: docs/environment.md)
        env = CrossingEnv("NC", config=cfg)
        obs, _ = env.reset(seed=1, options={"start_state": start})
        veh = obs[VEH][env.sim.veh_norm.index("veh_x")]
        ped = obs[PED][env.sim.ped_norm.index("veh_x_est")]
        speed = obs[VEH][env.sim.veh_norm.index("veh_speed")]
        if inside:
            assert 0.0 < veh < 1.0 and 0.0 < ped < 1.0 and 0.0 < speed < 1.0
            assert env.sim.veh_norm.denormalise(obs[VEH])[env.sim.veh_norm.index("veh_x")] == \
                pytest.approx(85.0)
        else:
            assert veh == 1.0 and ped == 1.0


def test_extent_is_saved_and_a_loaded_run_simulates_in_it(data_path: Path, tmp_path: Path) -> None:
    tr = start_run(TrainConfig(**TINY, steps=96, data=str(data_path)), tmp_path / "run")
    tr.run()
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["sim"]["extent"] == tr.sim.cfg.extent.to_dict()
    assert saved["data"]["extent"] == "derived"
    pol = load_run(tmp_path / "run")
    assert pol.sim_config.extent == tr.sim.cfg.extent != DEFAULT_EXTENT
    assert pol.sim_config.max_time == pol.sim_config.extent.time_limit
    # the evaluator simulates the run in its extent, and has nothing to warn about
    data = load_set(data_path)
    cfg = sim_config_for(data, 0.1, 20, policy=pol)
    assert cfg.extent == pol.sim_config.extent
    env = CrossingEnv(pol.variant, config=cfg)
    obs, _ = env.reset(seed=0, options={"start_state": start_states(data)[0]})
    ped_act, veh_act = pol.act(obs[PED][None], obs[VEH][None])
    assert np.all(np.isfinite(ped_act)) and np.all(np.isfinite(veh_act))
    assert policy_extent_warning(pol, data, "model VMC") is None


def test_data_outside_an_explicit_extent_is_an_error_with_the_numbers(
        data_path: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    n_far = int((data_veh_x(data_path) > 30.0).sum())
    out = tmp_path / "run"
    assert main(["--data", str(data_path), "--extent", "default", "--steps", "96", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{n_far} of 60 start states have veh_x outside (0, 30] m" in err
    assert not out.exists()
    # an explicit extent that holds the data trains in exactly that extent
    wide = {"approach_length": 100.0, "veh_speed_obs_max": 16.0}
    tr = start_run(TrainConfig(**TINY, data=str(data_path), extent=json.dumps(wide)), tmp_path / "ok")
    assert tr.sim.cfg.extent == ScenarioExtent(approach_length=100.0, veh_speed_obs_max=16.0)


def test_evaluating_a_run_outside_its_extent_warns_with_the_same_numbers(data_path: Path) -> None:
    data = load_set(data_path)
    counts = outside_extent(start_states(data), DEFAULT_EXTENT)
    assert counts.get("veh_x", 0) == int((data_veh_x(data_path) > 30.0).sum())

    class PaperRun:  # what load_run gives for a run trained in the paper's extent
        sim_config = SimConfig()

    msg = policy_extent_warning(PaperRun(), data, "model VMC")
    assert msg is not None and f"{counts['veh_x']} of 60 start states have veh_x outside" in msg
    assert msg == extent_warning(data, DEFAULT_EXTENT, "model VMC")


def test_constant_speed_set_trains_with_the_fixed_feature_reported(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = long_approach_set(tmp_path / "one_speed.csv", constant_speed=13.9)
    out = tmp_path / "run"
    assert main(["--data", str(path), "--variant", "NC", "--steps", "96", "--n-envs", "8",
                 "--net-arch", "16", "16", "--batch-size", "32", "--learning-starts", "48",
                 "--eval-every", "10000", "--eval-episodes", "4", "--buffer-size", "5000",
                 "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "held fixed" in err and "veh_speed = 13.9" in err
    saved = json.loads((out / "config.json").read_text())
    assert saved["data"]["fixed_features"] == {"veh_speed": pytest.approx(13.9)}
    kde = StartStateKDE(start_states(load_set(path)),
                        bounds=PhysicalBounds.from_extent(SimConfig.from_dict(saved["sim"]).extent))
    drawn = kde.sample_n(np.random.default_rng(0), 200)
    assert {s.veh_speed for s in drawn} == {13.9} and len({s.veh_x for s in drawn}) == 200


def test_remaining_kde_failure_names_the_features() -> None:
    rng = np.random.default_rng(0)
    states = []
    for _ in range(40):
        x = rng.uniform(10, 30)
        states.append(StartState(ped_x=rng.uniform(-3, 3), ped_y=-3.0 - rng.uniform(0, 2),
                                 ped_speed=rng.uniform(0.8, 1.6), ped_heading=0.0,
                                 veh_x=x, veh_speed=x / 3.0))  # speed a multiple of distance
    with pytest.raises(ValueError, match=r"ped_x, ped_y, ped_speed, veh_x, veh_speed.*linearly dependent"):
        StartStateKDE(states)


def test_default_extent_is_the_paper_s_setting(tmp_path: Path) -> None:
    """No --data: the default extent gives the old bounds and the same embedded draws; data
    inside the paper's extent derive it unchanged; runs saved without an extent load with it."""
    assert PhysicalBounds.from_extent(DEFAULT_EXTENT) == PhysicalBounds()
    a, b = EmbeddedStartSampler(), EmbeddedStartSampler(veh_x_range=(10.0, 30.0), veh_speed_range=(4.0, 13.0))
    assert [a.sample(np.random.default_rng(i)) for i in range(5)] == \
        [b.sample(np.random.default_rng(i)) for i in range(5)]
    near = [StartState(ped_x=1.0, ped_y=-3.0, ped_speed=1.2, ped_heading=0.0, veh_x=x, veh_speed=v)
            for x, v in ((12.0, 5.0), (25.0, 10.0), (18.0, 7.0))]
    assert extent_from_states(near) == DEFAULT_EXTENT
    old = SimConfig().to_dict()
    del old["extent"]
    assert SimConfig.from_dict(old) == SimConfig()
    with pytest.raises(ValueError, match=r"sim config\.extent: unknown field\(s\) \['approach'\]"):
        SimConfig.from_dict({"extent": {"approach": 50.0}})


def test_a_resumed_run_keeps_its_saved_extent(data_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A run saved in the paper's extent (e.g. before extents existed) resumes with its start
    states in that extent, with the data outside it warned about, not refused or re-derived."""
    from training.runfolder.site import training_site

    site = training_site(TrainConfig(**TINY, data=str(data_path)), resumed=DEFAULT_EXTENT)
    assert site.sim_cfg.extent == DEFAULT_EXTENT
    n_far = int((data_veh_x(data_path) > 30.0).sum())
    assert f"{n_far} of 60 start states have veh_x outside (0, 30] m" in capsys.readouterr().err
    assert max(site.sampler.sample(np.random.default_rng(i)).veh_x for i in range(50)) <= 30.0


def test_time_limit_leaves_a_slow_far_vehicle_time_to_arrive() -> None:
    """A vehicle 60 m out at 2 m/s needs 30 s to reach the crossing: the derived episode is
    longer than that (and t is observed over it), where the paper's 20 s would cut it off."""
    slow = [StartState(ped_x=1.0, ped_y=-3.0, ped_speed=1.2, ped_heading=0.0, veh_x=60.0 - k,
                       veh_speed=2.0 + 0.1 * k) for k in range(5)]
    e = extent_from_states(slow)
    assert e.time_limit > 60.0 / 2.0 > DEFAULT_EXTENT.time_limit
    env = CrossingEnv("NC", config=SimConfig(extent=e, max_time=e.time_limit))
    assert env.sim.ped_norm.features[env.sim.ped_norm.index("t")].high == e.time_limit
    assert env.sim.cfg.max_steps * env.sim.cfg.dt > 30.0


def test_a_run_is_evaluated_in_its_whole_saved_simulation(data_path: Path, tmp_path: Path) -> None:
    """Evaluation and fitting simulate a trained run as it was trained: its saved rewards and
    initial belief (not today's defaults) and its extent, at the data's site and dt; a given
    ``base`` (fitting.evaluate's --initial-belief) still keeps the run's extent."""
    from dataclasses import replace

    from pedmujoco.task.rewards import RewardConfig

    class Run:  # what training.loader.load_run gives: a policy with its saved SimConfig
        sim_config = SimConfig(reward=RewardConfig(arrive_base=55.0), initial_belief="paper",
                               extent=ScenarioExtent(approach_length=100.0))

    data = load_set(data_path)
    cfg = sim_config_for(data, 0.1, 20, policy=Run())
    assert cfg.reward.arrive_base == 55.0 and cfg.initial_belief == "paper"
    assert cfg.extent.approach_length == 100.0 and cfg.geometry == data.site
    over = sim_config_for(data, 0.1, 20, base=replace(SimConfig(), initial_belief="fixation"), policy=Run())
    assert over.initial_belief == "fixation" and over.extent.approach_length == 100.0
    assert sim_config_for(data, 0.1, 20).reward == RewardConfig()  # no run: today's defaults
