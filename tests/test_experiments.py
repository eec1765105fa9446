"""The crossing experiments (issue 28, deliverable 2): machinery with known answers, the
refusal of starts outside a run's extent, and the command on a tiny trained run and BC."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import tiny_settings

from fitting.experiments import command as cli
from fitting.experiments.grid import PedestrianStart, Trajectories, grid, split_inside
from fitting.experiments.measures import first_time, per_episode, wilson
from fitting.experiments.run import encounter, gap_acceptance
from pedmujoco.envs.policy import ConstantPolicy
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.observations import Normaliser, pedestrian_features
from pedmujoco.task.variants import get_variant
from pedmujoco.world.extent import EXTENT_PRESETS
from pedmujoco.world.geometry import AgentDims, SiteGeometry

NC = get_variant("NC")
LEEDS = dataclasses.replace(SimConfig(), extent=EXTENT_PRESETS["leeds"], max_time=25.0)
G_STAR = 3.25  # s, the scripted pedestrian's critical gap


class GapRule:
    """A pedestrian who crosses (2 m/s, straight) when the perceived gap to the vehicle's
    arrival exceeds ``g_star``, once started keeps going, and otherwise waits for the
    vehicle to pass; the driver keeps its speed. NC: the percept is the truth."""

    variant = NC
    dt = 0.1  # s

    def __init__(self, cfg: SimConfig, g_star: float = G_STAR) -> None:
        self.norm = Normaliser(pedestrian_features(NC, cfg.extent))
        self.kerb = cfg.geometry.kerb_near_y
        self.g_star = g_star

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
            ) -> tuple[np.ndarray, np.ndarray]:
        f = dict(zip(self.norm.names, self.norm.denormalise(obs_ped).T, strict=True))
        x, v = f["veh_x_est"], f["veh_speed_est"]
        gap = np.where(v > 0, x / np.maximum(v, 1e-6), np.inf)
        passed = x < -2.5  # the vehicle's rear is past the pedestrian's path
        go = (gap > self.g_star) | passed | (f["ped_y"] > self.kerb - 0.01)
        ped = np.zeros((len(obs_ped), 2))
        ped[:, 0] = np.where(go, 2.0, 0.0)
        return ped, np.zeros((len(obs_veh), 1))


def test_gap_acceptance_of_a_known_rule_steps_at_its_critical_gap() -> None:
    table = gap_acceptance(GapRule(LEEDS), LEEDS, speeds_mph=(25.0, 30.0), episodes=4)
    assert not table["refused"]
    for row in table["rows"]:
        p = row["ped_first"]["p"]
        assert p == (1.0 if row["gap_s"] > G_STAR else 0.0), row
        assert row["collision"]["p"] == 0.0
        if p == 1.0:  # it stepped out at once: onset = the 0.3 m to the kerb at 2 m/s
            assert row["onset_s"]["median"] == pytest.approx(0.15, abs=0.051)


def test_a_driver_that_never_brakes_never_yields_and_one_that_stops_always_does() -> None:
    ped = PedestrianStart(behind_kerb=2.0)
    keep = encounter(ConstantPolicy(NC, ped_speed=0.0, veh_accel=0.0), LEEDS, ped=ped, episodes=3)
    assert keep["rows"] and all(r["yield"]["p"] == 0.0 for r in keep["rows"])
    assert all(r["ped_first"]["p"] == 0.0 for r in keep["rows"])  # it stood: the vehicle passed
    stop = encounter(ConstantPolicy(NC, ped_speed=0.0, veh_accel=-5.0), LEEDS, ped=ped, episodes=3)
    assert all(r["yield"]["p"] == 1.0 for r in stop["rows"])


def test_starts_outside_the_runs_extent_are_refused_naming_the_extent() -> None:
    cells = grid([35 * 0.44704], [7.0, 7.4, 7.6])  # 109.5 m, 115.8 m, 118.9 m upstream
    inside, refused = split_inside(cells, PedestrianStart(), LEEDS)
    assert [c.gap for c in inside] == [7.0] and len(refused) == 2
    for why in refused.values():
        assert "outside the run's scenario extent leeds (approach_length 115 m" in why
        assert "veh_x outside" in why
    # the table lists them and simulates only the rest
    table = encounter(ConstantPolicy(NC), LEEDS, speed_kmh=50.0, ttas_s=(8.0, 8.5, 8.6), episodes=2)
    assert [r["tta_s"] for r in table["rows"]] == [8.0]  # 111.1 m: the farthest default cell
    assert [r["gap_s"] for r in table["refused"]] == [8.5, 8.6]
    with pytest.raises(ValueError, match=r"every cell is outside the run's extent; first: .*default"):
        gap_acceptance(ConstantPolicy(NC), SimConfig(), gaps_s=(5.0, 6.0), episodes=2)


def test_the_measures_on_hand_made_trajectories() -> None:
    assert first_time(np.array([[2.0, 1.0, -1.0], [0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), 0.1) \
        == pytest.approx([0.15, 0.0, np.nan], nan_ok=True)
    lo, hi = wilson(0, 20)
    assert lo == 0.0 and 0.1 < hi < 0.2 and wilson(20, 20)[1] == 1.0
    assert wilson(5, 10)[0] == pytest.approx(0.2366, abs=1e-4)  # the textbook value
    # pedestrian crosses y = 0 at 0.5 s; vehicle passes x = 0 at 1.5 s after halving its speed
    t = np.arange(21) * 0.1
    ped_y = np.minimum(-1.0 + 2.0 * t, 1.75)[None]
    veh_x = (15.0 - 10.0 * t)[None]
    speed = np.where(t < 0.3, 10.0, 4.0)[None]
    tr = Trajectories(0.1, np.zeros(1, int), np.zeros((1, 21)), ped_y, veh_x, speed, np.zeros(1, bool))
    m = per_episode(tr, SiteGeometry(), AgentDims())
    assert m["ped_first"][0] and m["yielded"][0]
    assert m["pet"][0] == pytest.approx(1.5 - 0.5)
    assert m["onset"][0] == 0.0  # it starts on the road
    # in the lane band (|y| <= 0.9 + 0.25 m) until 1.0 s: then 5 - 2.25 - 0.25 m ahead at 4 m/s
    assert m["min_ttc"][0] == pytest.approx(2.5 / 4.0)


def test_every_episode_is_seeded() -> None:
    a = gap_acceptance(GapRule(LEEDS), LEEDS, speeds_mph=(30.0,), gaps_s=(3.0, 4.0), episodes=2, seed=5)
    b = gap_acceptance(GapRule(LEEDS), LEEDS, speeds_mph=(30.0,), gaps_s=(3.0, 4.0), episodes=2, seed=5)
    assert json.dumps(a) == json.dumps(b)


TINY: dict[str, Any] = tiny_settings(learner_processes=1, tensorboard=False)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny NC run in the leeds extent without right of way (seconds to train)."""
    from training.sac.launch import train
    from training.settings.config import TrainConfig

    cfg = TrainConfig(**{**TINY, "variant": "NC", "steps": 240, "extent": "leeds", "right_of_way": "none"})
    return train(cfg, tmp_path_factory.mktemp("exp") / "run")


def test_the_command_on_a_run_with_a_fit_writes_the_table_and_the_figure(tiny_run: Path, tmp_path: Path,
                                                                          capsys) -> None:  # type: ignore[no-untyped-def]
    saved = json.loads((tiny_run / "config.json").read_text())
    assert saved["sim"]["right_of_way"] == "none" and saved["sim"]["extent"]["approach_length"] == 115.0
    fit = ROOT / "models" / "cqut" / "VMC" / "result.json"
    out = tmp_path / "out"
    args = [str(tiny_run), "--out", str(out), "--episodes", "2", "--fit", str(fit)]
    assert cli.main(["gap-acceptance", *args, "--gaps", "2,7.5", "--walking"]) == 0
    assert cli.main(["encounter", *args, "--tta", "3:8.5:2.75"]) == 0  # 3, 5.75 and 8.5 s (refused)
    err = capsys.readouterr().err
    assert "refused: run: 13.89 m/s x 8.5 s" in err and "leeds" in err
    gap = json.loads((out / "gap_acceptance.json").read_text())["models"]["run"]
    assert gap["right_of_way"] == "none" and gap["variant"] == "NC"
    assert gap["pedestrian_start"] == {"behind_kerb_m": 0.3, "walking": True}
    assert gap["population"]["mu"]["nu_ped"] == json.loads(fit.read_text())["best"]["mu_nu_ped"]
    assert len(gap["rows"]) == 5 and len(gap["refused"]) == 1  # 35 mph x 7.5 s = 117.3 m
    enc = json.loads((out / "encounter.json").read_text())["models"]["run"]
    assert [r["tta_s"] for r in enc["rows"]] == [3.0, 5.75]
    for row in enc["rows"]:
        assert set(row) >= {"ped_first", "yield", "min_ttc_s", "pet_s", "collision"}
        assert 0 <= row["yield"]["ci95"][0] <= row["yield"]["ci95"][1] <= 1
    for name in ("gap_acceptance.png", "encounter.png"):
        assert (out / name).stat().st_size > 1000


def test_the_command_on_bc_in_a_named_extent_and_its_refusals(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    bc = ROOT / "models" / "cqut" / "BC"
    out = tmp_path / "bc"
    assert cli.main(["encounter", f"BC={bc}", "--out", str(out), "--episodes", "2", "--tta", "4"]) == 0
    enc = json.loads((out / "encounter.json").read_text())["models"]["BC"]
    assert enc["variant"] == "NC" and enc["extent"].startswith("leeds")
    assert cli.main(["gap-acceptance", str(bc), "--out", str(out), "--extent", "default",
                     "--gaps", "5,6"]) == 2
    err = capsys.readouterr().err
    assert "every cell is outside the run's extent" in err and "default (approach_length 30 m" in err


def test_help_prints_and_exits_zero(capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0 and "gap-acceptance" in capsys.readouterr().out
