"""Output folders, unwritable destinations and misplaced outputs of the commands (issue 12).

Every command that writes a folder wants it new or empty and leaves any other folder
untouched; every destination is checked before any work (docs/reliability.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import pedmujoco.tools.destinations as dest
from fitting import bc_eval, evaluate, fit
from pedmujoco.views.gl import GLUnavailable
from pedmujoco.views.image_io import write_pngs
from training import views
from training.bc import pipeline as bc
from training.runfolder.run_dir import RUN_FORMAT

ROOT = Path(__file__).resolve().parents[1]


def holding_files(folder: Path) -> dict[str, bytes]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"notes.txt": b"keep me\n", "data.csv": b"a,b\n1,2\n"}
    for name, body in files.items():
        (folder / name).write_bytes(body)
    (folder / "sub").mkdir()
    (folder / "sub" / "deep.bin").write_bytes(b"\x00\x01")
    return {**files, "sub/deep.bin": b"\x00\x01"}


def still_there(folder: Path, files: dict[str, bytes]) -> None:
    for name, body in files.items():
        assert (folder / name).read_bytes() == body, name
    assert sorted(p.name for p in folder.iterdir()) == sorted({n.split("/")[0] for n in files})


def run_module(module: str, args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    e = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=e, capture_output=True,
                          text=True, timeout=300)


def test_frames_dot_in_a_folder_holding_files_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    files = holding_files(tmp_path / "work")
    monkeypatch.chdir(tmp_path / "work")
    assert views.main(["render", "--demo-policy", "constant", "--variant", "VMC", "--frames", "."]) == 2
    assert "working folder" in capsys.readouterr().err
    assert views.main(["render", "--demo-policy", "constant", "--frames", "sub"]) == 2
    assert "not empty" in capsys.readouterr().err
    still_there(tmp_path / "work", files)


@pytest.mark.parametrize("module", ["pedmujoco.render", "pedmujoco.record"])
def test_the_old_commands_name_the_new_one_and_touch_nothing(tmp_path: Path, module: str) -> None:
    files = holding_files(tmp_path)
    r = run_module(module, ["--demo-policy", "constant", "--variant", "VMC", "--frames", "."], tmp_path)
    assert r.returncode != 0
    assert f"python -m training.views {module.split('.')[1]}" in r.stderr
    still_there(tmp_path, files)


def test_write_pngs_never_deletes_what_a_folder_holds(tmp_path: Path) -> None:
    files = holding_files(tmp_path / "f")
    frame = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(FileExistsError, match="not an empty folder"):
        write_pngs([frame, frame], tmp_path / "f")
    still_there(tmp_path / "f", files)
    (tmp_path / "empty").mkdir()
    assert write_pngs([frame, frame], tmp_path / "empty") == 2  # an empty folder is fine
    assert sorted(p.name for p in (tmp_path / "f").parent.iterdir()) == ["empty", "f"]  # no temp left


def test_bogus_mujoco_gl_is_an_error_line(tmp_path: Path) -> None:
    r = run_module("training.views", ["render", "--demo-policy", "constant", "--out", "x.mp4"], tmp_path,
                   MUJOCO_GL="bogus")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("error:") and "MUJOCO_GL" in r.stderr and "bogus" in r.stderr


def test_record_frames_without_gl_exits_non_zero(tmp_path: Path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    def no_gl(*a: object, **k: object) -> None:
        raise GLUnavailable("no OpenGL backend (simulated)")

    monkeypatch.setattr(views, "make_renderer", no_gl)
    rrd = tmp_path / "x.rrd"
    assert views.main(["record", "--demo-policy", "constant", "--frames", "--rrd", str(rrd)]) == 2
    assert "error: --frames" in capsys.readouterr().err and not rrd.exists()
    assert views.main(["record", "--demo-policy", "constant", "--rrd", str(rrd)]) == 0  # no frames asked
    assert rrd.exists()


def _deny(monkeypatch, folder: Path) -> None:  # type: ignore[no-untyped-def]
    """os.access says 'not writable' for ``folder`` (as root every folder is writable)."""
    real = os.access
    monkeypatch.setattr(dest.os, "access", lambda p, m: False if Path(p) == folder else real(p, m))


def _plot(ro: Path, data: Path) -> int:
    from data.plot import main

    return main([str(data), "--pair", "p0", "--out", str(ro / "p.png")])


COMMANDS: dict[str, Callable[[Path, Path], int]] = {
    "training.views render": lambda ro, data: views.main(
        ["render", "--demo-policy", "constant", "--frames", str(ro / "frames")]),
    "training.views render --out": lambda ro, data: views.main(
        ["render", "--demo-policy", "constant", "--out", str(ro / "e.mp4")]),
    "data.plot": _plot,
    "training.bc.pipeline": lambda ro, data: bc.main(["--data", str(data), "--out", str(ro / "bc")]),
    "fitting.evaluate": lambda ro, data: evaluate.main(
        ["--data", str(data), "--model", "NC=constant:NC", "--out", str(ro / "ev")]),
    "fitting.fit": lambda ro, data: fit.main(
        ["--run", "constant:NC", "--data", str(data), "--out", str(ro / "fit"), "--no-progress"]),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_unwritable_out_is_refused_before_any_work(tmp_path: Path, monkeypatch, capsys, command: str) -> None:  # type: ignore[no-untyped-def]
    ro = tmp_path / "ro"
    ro.mkdir()
    _deny(monkeypatch, ro)
    # No data file at all: the destination is refused before the data would be read.
    assert COMMANDS[command](ro, tmp_path / "no_such.csv") == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "not writable" in err, err
    assert list(ro.iterdir()) == []


def _sac_run(folder: Path) -> dict[str, bytes]:
    folder.mkdir()
    files = {"config.json": json.dumps({"format": RUN_FORMAT, "variant": "VMC"}).encode(),
             "pedestrian.zip": b"PK..."}
    for name, body in files.items():
        (folder / name).write_bytes(body)
    return files


@pytest.mark.parametrize("command", ["training.bc.pipeline", "fitting.evaluate", "fitting.bc_eval"])
def test_bc_and_evaluate_refuse_a_sac_run_folder(tmp_path: Path, capsys, command: str) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    files = _sac_run(run)
    data = str(tmp_path / "no_such.csv")
    rc = {"training.bc.pipeline": lambda: bc.main(["--data", data, "--out", str(run)]),
          "fitting.evaluate": lambda: evaluate.main(["--data", data, "--model", "NC=constant:NC",
                                                     "--out", str(run)]),
          "fitting.bc_eval": lambda: bc_eval.main(["--data", data, "--bc", str(run)])}[command]()
    assert rc == 2
    assert "is a SAC training run folder" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == sorted(files)


@pytest.mark.parametrize("command", ["training.bc.pipeline", "fitting.evaluate"])
def test_bc_out_holding_files_is_refused(tmp_path: Path, capsys, command: str) -> None:  # type: ignore[no-untyped-def]
    files = holding_files(tmp_path / "o")
    data, out = str(tmp_path / "x.csv"), str(tmp_path / "o")
    rc = (bc.main(["--data", data, "--out", out]) if command == "training.bc.pipeline" else
          evaluate.main(["--data", data, "--model", "NC=constant:NC", "--out", out]))
    assert rc == 2
    assert "not empty" in capsys.readouterr().err
    still_there(tmp_path / "o", files)


def test_fit_refuses_a_non_empty_out_without_resume(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "fit"
    out.mkdir()
    (out / "result.json").write_text('{"evaluations": 30}')
    (out / "checkpoint.json").write_text('{"evaluations": [1, 2, 3]}')
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    args = ["--run", "constant:NC", "--data", str(tmp_path / "x.csv"), "--no-progress", "--seed", "9"]
    assert fit.main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "--resume" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    fit.main([*args, "--out", str(tmp_path / "new"), "--resume"])
    assert "starting from scratch" in capsys.readouterr().err
