"""Issue 30, items 5-7, 12, 16, 18, 20, 21: the newer surfaces on hostile but realistic input.

Reset options (unknown keys, options that are not a dict), the extent's upper bounds (one
table with the start-state limits), ``fitting.fit --resume`` of another run, the exporter's
error lines and folder mode, the CQUT reader on files that are not UTF-8, the single-agent
env's step() before reset(), an ``--extent`` file with a byte-order mark, and training and
evaluation counting the same start states outside an extent. Each test failed before the fix.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import pair_meta, synthetic_pair, write_pairs

from data.canonical.load import DataFormatError, load_set
from data.derived.start_extent import extent_from_states, extent_warning
from data.readers import cqut
from fitting import fit
from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.envs.wrappers import single_agent
from pedmujoco.world.extent import DEFAULT_EXTENT, ScenarioExtent
from pedmujoco.world.start_states import START_LIMITS, StartState, check_start_state
from training import export
from training.runfolder.site import parse_extent
from training.sac import run as sac_cli

GOOD = StartState(0.0, -4.0, 1.2, 0.0, 25.0, 8.0)
ACTIONS = {PED: np.array([1.2, 0.0, 0.0]), VEH: np.array([0.0])}



# --------------------------------------------------------------------------- item 5: reset options
@pytest.mark.parametrize("agent", [None, PED, VEH])
def test_unknown_reset_option_names_the_key_and_the_known_ones(agent: str | None) -> None:
    env = CrossingEnv("VMC") if agent is None else single_agent("VMC", agent)
    with pytest.raises(ValueError, match=r"unknown reset option 'start_sate'.*start_state.*population"):
        env.reset(seed=0, options={"start_sate": GOOD})


def test_pettingzoos_probe_option_is_still_accepted() -> None:
    """parallel_api_test resets with ``options={"options": 1}``: that probe key is tolerated."""
    obs, _ = CrossingEnv("VMC").reset(seed=0, options={"options": 1})
    assert set(obs) == {PED, VEH}


@pytest.mark.parametrize("options", ["abc", [1, 2], 3.0])
def test_options_that_are_not_a_dict_leave_the_episode_as_it_was(options: object) -> None:
    """A refused reset changes nothing: the next step() is the one it would have been."""
    env, ref = CrossingEnv("VMC"), CrossingEnv("VMC")
    for e in (env, ref):
        e.reset(seed=3)
        e.step(ACTIONS)
    with pytest.raises(ValueError, match=r"reset\(options=\.\.\.\) must be a dict.*start_state"):
        env.reset(seed=0, options=options)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"start_state\.veh_x"):  # a bad value: the same promise
        env.reset(seed=9, options={"start_state": GOOD._replace(veh_x=1e9)})
    got, want = env.step(ACTIONS), ref.step(ACTIONS)
    for a in (PED, VEH):
        np.testing.assert_array_equal(got[0][a], want[0][a])
        assert got[1][a] == want[1][a]
    # and the next unseeded reset draws from the same stream as if nothing had been refused
    np.testing.assert_array_equal(env.reset()[0][PED], ref.reset()[0][PED])


def test_single_agent_options_not_a_dict_is_a_value_error_and_step_goes_on() -> None:
    env, ref = single_agent("VMC"), single_agent("VMC")
    env.reset(seed=1)
    ref.reset(seed=1)
    with pytest.raises(ValueError, match=r"reset\(options=\.\.\.\) must be a dict"):
        env.reset(seed=0, options="abc")  # type: ignore[arg-type]
    np.testing.assert_array_equal(env.step(ACTIONS[PED])[0], ref.step(ACTIONS[PED])[0])


# --------------------------------------------------------------------------- item 18
@pytest.mark.parametrize("agent", [PED, VEH])
def test_single_agent_step_before_reset_says_so(agent: str) -> None:
    env = single_agent("VMC", agent)
    with pytest.raises(RuntimeError, match=r"called before the first reset\(\); call reset\(\) first"):
        env.step(ACTIONS[agent])


# --------------------------------------------------------------------------- item 6: upper bounds
@pytest.mark.parametrize(("field", "limit"), [
    ("approach_length", START_LIMITS["veh_x"][1]),
    ("veh_x_obs_margin", START_LIMITS["veh_x"][1]),
    ("veh_speed_limit", START_LIMITS["veh_speed"][1]),
    ("veh_speed_obs_max", START_LIMITS["veh_speed"][1]),
    ("ped_zone", START_LIMITS["ped_x"][1]),
])
def test_extent_fields_have_the_start_states_upper_limits(field: str, limit: float) -> None:
    big = dict(approach_length=limit, veh_speed_max=13.0, veh_speed_limit=limit) \
        if field == "veh_speed_limit" else {field: limit}
    ScenarioExtent.from_dict(big)  # the limit itself is accepted
    with pytest.raises(ValueError, match=rf"extent: .*{field} = 1e\+09.* above .*{limit}"):
        ScenarioExtent.from_dict({field: 1e9})


def test_time_limit_has_an_upper_bound() -> None:
    with pytest.raises(ValueError, match=r"time_limit = 1e\+09 .*above"):
        ScenarioExtent(time_limit=1e9)


def test_extent_limits_and_start_state_limits_are_one_table() -> None:
    """A start at the extent's largest approach is one reset accepts, and one beyond is not."""
    far = START_LIMITS["veh_x"][1]
    env = CrossingEnv("NC", config=_cfg(ScenarioExtent(approach_length=far)))
    env.reset(seed=0, options={"start_state": GOOD._replace(veh_x=far)})
    with pytest.raises(ValueError, match="start_state.veh_x"):
        check_start_state(GOOD._replace(veh_x=far + 1.0))


def _cfg(extent: ScenarioExtent):  # type: ignore[no-untyped-def]
    from pedmujoco.sim.batch import SimConfig

    return SimConfig(extent=extent)


def test_training_refuses_an_extent_beyond_the_limits(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    assert sac_cli.main(["--extent", '{"approach_length": 1e9}', "--steps", "8", "--out", str(out),
                         "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --extent: ") and "approach_length" in err and "120" in err, err
    assert not out.exists()


def test_derived_extent_stays_inside_the_limits() -> None:
    """Data 115 m out derive the 120 m limit (not 126.5 m); data beyond a limit are named."""
    near = StartState(1.0, -3.0, 1.2, 0.0, 115.0, 10.0)
    assert extent_from_states([near]).approach_length == START_LIMITS["veh_x"][1]
    with pytest.raises(ValueError, match=r"veh_x.* 150\.0 m .*120\.0"):
        extent_from_states([near._replace(veh_x=150.0)])


# --------------------------------------------------------------------------- item 20
def test_extent_file_with_a_utf8_bom_is_accepted(tmp_path: Path) -> None:
    f = tmp_path / "extent.json"
    f.write_bytes(b"\xef\xbb\xbf" + json.dumps({"approach_length": 60.0}).encode())
    assert parse_extent(str(f)) == ScenarioExtent(approach_length=60.0)


def test_extent_file_not_utf8_is_an_error_naming_it(tmp_path: Path) -> None:
    f = tmp_path / "extent.json"
    f.write_bytes('{"approach_length": 60.0} \u00b0'.encode("latin-1"))
    with pytest.raises(ValueError, match=rf"--extent {re.escape(str(f))}: .*not UTF-8"):
        parse_extent(str(f))


# --------------------------------------------------------------------------- item 21
def _long_pairs(path: Path) -> Path:
    """3 pairs of 6 s: the vehicle at 60 m, 40 m and 20 m at the 2 s segment starts."""
    return write_pairs(path, [synthetic_pair(f"p{k}", 61, 0.1, 60.0, 10.0, 0.0, -2.0 + k, -5.0, 0.5,
                                             meta=pair_meta("c0", k, 100 + k)) for k in range(3)])


def test_training_and_evaluation_count_the_same_start_states(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    data = _long_pairs(tmp_path / "long.csv")
    assert sac_cli.main(["--data", str(data), "--extent", "default", "--steps", "8",
                         "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    trained = re.search(r"\d+ of \d+ start states have veh_x outside \(0, [\d.]+\] m", err)
    warned = extent_warning(load_set(data), DEFAULT_EXTENT, "model VMC")
    assert trained is not None and warned is not None
    assert trained.group(0) == "6 of 9 start states have veh_x outside (0, 30] m"
    assert trained.group(0) in warned, warned


# --------------------------------------------------------------------------- item 7: fit resume
def _fit_data(tmp_path: Path) -> Path:
    g = np.random.default_rng(0)
    pairs = []
    for i in range(3):
        v, x0 = g.uniform(6, 12), g.uniform(15, 30)
        pairs.append(synthetic_pair(f"p{i}", 21, 0.1, x0, v, 0.0, g.uniform(-4, 4), -4.0, 1.2,
                                    meta=pair_meta("c0", i, 10 + i)))
    return write_pairs(tmp_path / "d.csv", pairs)


def test_fit_resume_of_another_run_is_refused(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    data = _fit_data(tmp_path)
    out = tmp_path / "fit"
    common = ["--data", str(data), "--iters", "4", "--initial", "2", "--repeats", "1",
              "--no-progress", "--out", str(out)]
    assert fit.main(["--run", "constant:VMC", *common]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    for other in ("constant:NC", "constant:MC"):
        assert fit.main(["--run", other, *common, "--resume"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --resume: ") and "constant:VMC" in err and other in err, err
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert fit.main(["--run", "constant:VMC", *common, "--resume"]) == 0  # the same run resumes


def test_fit_resume_into_an_interrupted_folder_of_another_run_is_refused(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Killed before fit.json was written: the checkpoint alone says whose folder it is."""
    data = _fit_data(tmp_path)
    out = tmp_path / "fit"
    common = ["--data", str(data), "--iters", "4", "--initial", "2", "--repeats", "1",
              "--no-progress", "--out", str(out)]
    assert fit.main(["--run", "constant:VMC", *common]) == 0
    for name in ("fit.json", "result.json"):
        (out / name).unlink()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert fit.main(["--run", "constant:NC", *common, "--resume"]) == 2
    assert "checkpoint.json" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


# --------------------------------------------------------------------------- item 12: export
@pytest.fixture(scope="module")
def run_dir(tiny_vmc_run: Path) -> Path:
    return tiny_vmc_run  # conftest's, shared with tests/test_export.py: tests copy it to change it


def test_export_of_a_truncated_zip_is_an_error_line(run_dir: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad"
    shutil.copytree(run_dir, bad)
    z = bad / "pedestrian.zip"
    z.write_bytes(z.read_bytes()[:1000])
    assert export.main([str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "pedestrian.zip" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_export_out_dot_and_unwritable_parent_are_error_lines(run_dir: Path, tmp_path: Path,
                                                             monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert export.main([str(run_dir), "--out", "."]) == 2
    assert capsys.readouterr().err.startswith("error: --out .: is the working folder")
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr("pedmujoco.tools.destinations.os.access",
                        lambda p, m: False if Path(p) == ro else real(p, m))
    assert export.main([str(run_dir), "--out", str(ro / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out ") and "not writable" in err, err
    monkeypatch.undo()

    def denied(*a: object, **k: object) -> str:
        raise PermissionError(13, "Permission denied", str(ro))

    monkeypatch.setattr(export.tempfile, "mkdtemp", denied)  # a place os.access got wrong
    assert export.main([str(run_dir), "--out", str(ro / "y")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Permission denied" in err and "Traceback" not in err, err


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o755), (0o077, 0o700), (0o002, 0o775)])
def test_export_folder_follows_the_umask(run_dir: Path, tmp_path: Path, umask: int, mode: int) -> None:
    old = os.umask(umask)
    try:
        out = export.export_run(run_dir, tmp_path / "exported")
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == mode


def test_export_errors_start_with_error(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert export.main([str(tmp_path / "no_run"), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


# --------------------------------------------------------------------------- item 16: CQUT encodings
def _cqut_text() -> str:
    rows = [["1", f"{x:.2f}", "8.0", "1.2", "0", "0", f"{30 - x:.2f}", "2.0", "5.0", "0", "0",
             "10.0", "1.5", "", "", ""] for x in np.arange(0.0, 3.0, 0.1)]
    return "".join("\t".join(r) + "\r\n" for r in rows)


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_cqut_utf16_file_names_file_and_row(tmp_path: Path, encoding: str) -> None:
    f = tmp_path / "CP1.txt"
    f.write_bytes(_cqut_text().encode(encoding))
    with pytest.raises(DataFormatError, match=rf"{re.escape(str(f))}: row 1: .*UTF-16.*save it as UTF-8"):
        cqut.read_events(files=[f])


def test_cqut_non_utf8_byte_names_file_row_and_column(tmp_path: Path) -> None:
    lines = _cqut_text().split("\r\n")
    lines[3] = lines[3].replace("\t5.0\t", "\t5.0\xb0\t", 1)  # a degree sign in veh_speed, Latin-1
    f = tmp_path / "CP1.txt"
    f.write_bytes("\r\n".join(lines).encode("latin-1"))
    with pytest.raises(DataFormatError,
                       match=rf"{re.escape(str(f))}: row 4, column 'veh_speed': byte 0xb0 is not UTF-8"):
        cqut.read_events(files=[f])


def test_cqut_bad_encoding_is_an_error_line_of_the_cli(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from data.extract import main

    (tmp_path / "CP1.txt").write_bytes(_cqut_text().encode("utf-16"))
    assert main(["--source", "cqut", "--root", str(tmp_path), "--out", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "CP1.txt: row 1" in err and "UTF-16" in err, err
