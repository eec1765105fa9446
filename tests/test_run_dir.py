"""The run folder carries its whole simulation; older runs load or are refused by version."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import TINIER_TRAIN, tiny_config

from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.rewards import RewardConfig
from pedmujoco.world.geometry import AgentDims, SiteGeometry
from training.loader import load_run
from training.runfolder.run_dir import RunError, read_run_config, sim_config_from_run
from training.sac.launch import resume_run, train

TINY = tiny_config(TINIER_TRAIN, variant="VMC", steps=96, n_envs=8, learning_starts=48, log_every=48)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train(TINY, tmp_path_factory.mktemp("runs") / "run")


def _edit_config(run: Path, tmp: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    """A copy of the run's config and models with config.json changed by ``edit``."""
    out = tmp / "edited"
    out.mkdir()
    for name in ("pedestrian.zip", "vehicle.zip"):
        (out / name).write_bytes((run / name).read_bytes())
    d = json.loads((run / "config.json").read_text())
    edit(d)
    (out / "config.json").write_text(json.dumps(d))
    return out


def test_sim_config_round_trips_with_every_nested_field() -> None:
    cfg = SimConfig(dt=0.05, gaze_max=1.0, veh_accel_sd=3.0, geometry=SiteGeometry(lane_width=4.0,
                    kerb_near_y=-2.0, kerb_far_y=2.0), dims=AgentDims(ped_eye_height=1.5),
                    reward=RewardConfig(nonyield=-10.0))
    assert SimConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match=r"sim\.reward: unknown field\(s\) \['bonus'\]"):
        SimConfig.from_dict({**cfg.to_dict(), "reward": {"bonus": 1.0}}, where="sim")


def test_a_run_saves_its_whole_simulation_and_loads_it_back(run: Path) -> None:
    d = read_run_config(run)
    assert d["format_version"] == 2 and d["sim"] == SimConfig().to_dict()
    assert load_run(run).sim_config == SimConfig()


def test_a_changed_simulation_is_what_the_loaded_run_uses(run: Path, tmp_path: Path) -> None:
    def edit(d: dict) -> None:
        d["sim"]["reward"]["collision"] = -99.0
        d["sim"]["dims"]["ped_eye_height"] = 1.4
    pol = load_run(_edit_config(run, tmp_path, edit))
    assert pol.sim_config.reward.collision == -99.0 and pol.sim_config.dims.ped_eye_height == 1.4


def test_a_version_1_run_still_loads_with_todays_defaults_for_what_it_did_not_save(
        run: Path, tmp_path: Path) -> None:
    def edit(d: dict) -> None:
        d["format_version"] = 1
        d["sim"] = {"dt": 0.1, "max_time": 15.0, "geometry": d["sim"]["geometry"]}
    pol = load_run(_edit_config(run, tmp_path, edit))
    # ... except the initial belief: the paper's reading, the one such a run was trained with.
    assert pol.sim_config == replace(SimConfig(), max_time=15.0, initial_belief="paper")


def test_unknown_format_version_is_refused_naming_it(run: Path, tmp_path: Path) -> None:
    path = _edit_config(run, tmp_path, lambda d: d.update(format_version=7))
    with pytest.raises(RunError, match="run format version 7"):
        load_run(path)


def test_saved_action_boxes_are_checked_against_the_simulation(run: Path, tmp_path: Path) -> None:
    d = read_run_config(run)
    sim_config_from_run(d, "ok")  # the run's own boxes match

    def edit(d: dict) -> None:
        d["sim"]["veh_accel_max"] = 4.0  # the simulation now allows more than the policy learnt
    with pytest.raises(RunError, match="vehicle action box .* differs"):
        load_run(_edit_config(run, tmp_path, edit))


def test_a_version_1_checkpoint_is_refused_naming_the_version(run: Path, tmp_path: Path) -> None:
    out = tmp_path / "old"
    out.mkdir()
    for p in run.rglob("*"):
        if p.is_file():
            (out / p.relative_to(run)).parent.mkdir(parents=True, exist_ok=True)
            (out / p.relative_to(run)).write_bytes(p.read_bytes())
    st_path = out / "checkpoint" / "state.pkl"
    st = pickle.loads(st_path.read_bytes())
    del st["checkpoint_version"]
    st_path.write_bytes(pickle.dumps(st))
    with pytest.raises(RunError, match="checkpoint of run format version 1"):
        resume_run(out, {"steps": 200})
