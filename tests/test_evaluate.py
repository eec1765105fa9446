"""The evaluation CLI: a replay of the real data scores at its best, fit results set the
population, and bad input gets a clear error."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import META, synthetic_pair

from data.canonical.load import Pair, make_set, write_set
from fitting.evaluate import main
from fitting.measures.features import FEATURES


def _pair(pid: str, ped_x0: float, veh_x0: float, veh_v: float, veh_a: float, dt: float) -> Pair:
    """conftest's 6 s pair with a pedestrian who sways (5 cm at 1 + ped_x0 rad/s)."""
    p = synthetic_pair(pid, int(round(6.0 / dt)) + 1, dt, veh_x0, veh_v, veh_a, ped_x0, -4.0, 1.3,
                       meta=META)
    wobble = 0.05 * np.sin(p.t * (1.0 + ped_x0))
    return dataclasses.replace(p, ped_x=p.ped_x + wobble, ped_speed=p.ped_speed + wobble,
                               ped_heading=0.1 * wobble)


def _write(tmp: Path, dt: float = 0.1) -> Path:
    pairs = [_pair("a", 0.5, 25.0, 8.0, -1.0, dt), _pair("b", -1.0, 8.0, 6.0, 0.0, dt),
             _pair("c", 2.0, 20.0, 7.0, -1.5, dt)]
    path = tmp / "syn.csv"
    write_set(make_set(pairs, "synthetic", dt), path)
    return path


def test_replay_is_at_its_best_and_the_report_is_complete(tmp_path: Path) -> None:
    data = _write(tmp_path)
    fit = tmp_path / "result.json"
    fit.write_text(json.dumps({"best": {"mu_w_veh": 2.0, "sigma_w_veh": 0.2}, "nll": 1.0}))
    out = tmp_path / "rep"
    rc = main(["--data", str(data), "--model", "human=replay", "--model", "MC=constant:MC",
               "--fit", f"MC={fit}", "--out", str(out), "--repeats", "2"])
    assert rc == 0
    doc = json.loads((out / "table.json").read_text())
    human, mc = doc["models"]["human"], doc["models"]["MC"]
    assert human["ADE"] == 0.0 and human["FDE"] == 0.0
    assert all(human["features"][f]["KS"] == 0.0 for f in FEATURES)
    assert human["outcomes"]["agreement"] == 1.0
    assert mc["ADE"] > 0.1 and mc["FDE"] > mc["ADE"]  # a constant policy drifts from the data
    assert human["reverse"]["NLL"] < mc["reverse"]["NLL"]  # the real values are where the replay is
    assert mc["population"]["mu_w_veh"] == 2.0 and "fitted" in mc["population_source"]
    assert set(human["outcomes"]) >= {"vehicle_first", "ped_first_yield", "ped_first_no_yield"}
    assert sum(human["outcomes"][o] for o in ("vehicle_first", "ped_first_yield", "ped_first_no_yield",
                                               "undecided")) == pytest.approx(1.0)
    # The bounded NLL is reported beside the NLL and never exceeds it (the floor only lifts
    # the density); the replay's samples are the data, where the floor never acts.
    assert mc["bounded_NLL"] <= mc["NLL"] and human["bounded_NLL"] == pytest.approx(human["NLL"])
    assert all(mc["features"][f]["bounded_NLL"] <= mc["features"][f]["NLL"] for f in FEATURES)
    assert doc["meta"]["initial_belief"] == {"MC": "fixation"}  # not a run: the default
    md = (out / "table.md").read_text()
    assert "| ADE (m) | **0.00** |" in md and "| bounded NLL |" in md
    for fig in ("distributions.png", "trajectories.png", "speed_profiles.png", "target_accel.png"):
        assert (out / fig).stat().st_size > 1000
    assert not (out / "gaze.png").exists()  # MC has no gaze


def test_dt_mismatch_names_the_pair(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _write(tmp_path, dt=0.2)
    rc = main(["--data", str(data), "--model", "NC=constant:NC", "--out", str(tmp_path / "o"),
               "--no-figures"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "model NC" in err and "pair a: dt 0.2 s" in err and "0.1 s" in err


def test_run_folder_of_another_variant_is_refused(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from training.runfolder.run_dir import RUN_FORMAT

    run = tmp_path / "run_mc"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"format": RUN_FORMAT, "variant": "MC",
                                                 "settings": {}, "sim": {}}))
    rc = main(["--data", str(_write(tmp_path)), "--model", f"VMC={run}", "--out", str(tmp_path / "o"),
               "--no-figures"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "model VMC" in err and "MC" in err and "not VMC" in err


def test_unknown_fit_name_and_bad_spec_are_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = str(_write(tmp_path))
    assert main(["--data", data, "--model", "human=replay", "--fit", "VMC=x.json", "--out",
                 str(tmp_path / "o")]) == 2
    assert "unknown model" in capsys.readouterr().err
    assert main(["--data", data, "--model", "X=/no/such/dir", "--out", str(tmp_path / "o")]) == 2
    assert "model X" in capsys.readouterr().err
