"""``python -m fitting.study_publish`` never deletes what it did not write, and checks
everything before it writes anything (issue 30, items 1-3 and 8; docs/reliability.md).

Why a synthetic study: publish computes nothing, it copies the files of a finished
study's tasks. A folder with the layout of a finished smoke study (study.json,
results.json, REPORT.md, figures/, tasks/<id>/...) exercises every path of publish in
milliseconds, where a real Ray study costs minutes; tests/test_study.py publishes a real
one and loads its models.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fitting.study.publish import main
from fitting.study.publish_checks import BC_FILES, FIT_FILES, RUN_FILES

ROOT = Path(__file__).resolve().parents[1]
VARIANTS, SEEDS = ["NC", "VMC"], [0, 1]
SETTINGS = {"profile": "smoke", "data": "d.csv", "variants": VARIANTS, "seeds": SEEDS, "folds": 2,
            "iters": 4, "initial": 2, "repeats": 1, "train": {"steps": 64}}
FILES = {"bc": BC_FILES, "train": RUN_FILES, "fit": FIT_FILES, "evaluate": ("table.json",)}


def make_study(root: Path) -> Path:
    """A finished study S in ``root``: every task done, every file publish copies present."""
    s = root / "S"
    ids = [f"{k}-{v}-s{seed}" for k in ("train", "fit") for v in VARIANTS for seed in SEEDS]
    ids += [f"{k}-s{seed}" for k in ("bc", "evaluate-data") for seed in SEEDS]
    tasks = {}
    for tid in ids:
        d = s / "tasks" / tid
        d.mkdir(parents=True)
        for n in (*FILES[tid.split("-")[0]], "task.json"):
            (d / n).write_text(f"{tid}/{n}\n")
        tasks[tid] = {"kind": tid.split("-")[0], "status": "done"}
    (s / "study.json").write_text(json.dumps({"settings": SETTINGS, "tasks": tasks}))
    (s / "results.json").write_text(json.dumps({"models": {}, "incomplete": []}))
    (s / "REPORT.md").write_text("# report 1\n")
    (s / "figures").mkdir()
    (s / "figures" / "reward_curves.png").write_bytes(b"\x89PNG small enough to be copied as it is")
    return s


@pytest.fixture
def study(tmp_path: Path) -> Path:
    return make_study(tmp_path)


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file (and symlink) under ``root``, relative path -> content."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = os.readlink(p).encode()
        elif p.is_file():
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


def refused(argv: list[str], capsys: pytest.CaptureFixture[str], *words: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("error: "), err
    for w in words:
        assert w in err, err
    return err


# --- the must-hold: no destination it did not write loses a file ----------------------------

WHERE = ["study", "parent", "dot", "up-to-cwd", "foreign", "inside-study", "link-to-study", "root"]


@pytest.mark.parametrize("flag", ["--report", "--models"])
@pytest.mark.parametrize("replace", [False, True], ids=["", "replace"])
@pytest.mark.parametrize("where", WHERE)
def test_no_destination_it_did_not_write_loses_a_file(study: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str], where: str,
                                                       replace: bool, flag: str) -> None:
    """Item 1 and the must-hold: ``--report``/``--models`` at S, at S's parent, at the
    working folder (``.`` and ``../W`` from inside W), at a foreign non-empty folder, inside
    S, at a link to S and at ``/``: an ``error:`` line naming the flag, exit 2, and every
    file under the test's folder exactly as before (was: S/tasks, the parent, W deleted;
    ``--report . --replace`` a ValueError traceback)."""
    w, f = tmp_path / "W", tmp_path / "F"
    (w / "sub").mkdir(parents=True)
    (w / "notes.txt").write_text("mine\n")
    (w / "sub" / "deep.txt").write_text("mine too\n")
    (f / "sub").mkdir(parents=True)
    (f / "sub" / "a.txt").write_text("foreign\n")
    (tmp_path / "link").symlink_to(study)
    dest = {"study": str(study), "parent": str(tmp_path), "dot": ".", "up-to-cwd": "../W", "foreign": str(f),
            "inside-study": str(study / "tasks"), "link-to-study": str(tmp_path / "link"), "root": "/"}[where]
    monkeypatch.chdir(w)
    before, around = snapshot(tmp_path), sorted(os.listdir(tmp_path.parent))
    refused([str(study), flag, dest, *(["--replace"] if replace else [])], capsys, flag)
    assert snapshot(tmp_path) == before
    assert sorted(os.listdir(tmp_path.parent)) == around  # no DEST.partial beside S's parent


def test_dot_replace_is_an_error_line_in_a_real_process(study: Path, tmp_path: Path) -> None:
    """``--report . --replace`` from a real process: exit 2, no traceback (was ValueError)."""
    w = tmp_path / "W"
    w.mkdir()
    (w / "notes.txt").write_text("mine\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "fitting.study_publish", str(study), "--report", ".", "--replace"]
    r = subprocess.run(argv, cwd=w, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: --report .") and "Traceback" not in r.stderr, r.stderr
    assert (w / "notes.txt").read_text() == "mine\n"


def test_replace_replaces_only_what_an_earlier_publish_wrote(study: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Item 1: an earlier publish's folder is replaced with ``--replace`` (and refused
    without); a file a user added to it, or the other kind of published folder, is refused
    and kept (was: replaced whole)."""
    rep, mod = tmp_path / "out" / "rep", tmp_path / "out" / "mod"
    both = [str(study), "--report", str(rep), "--models", str(mod)]
    assert main(both) == 0
    assert sorted(p.name for p in mod.iterdir()) == ["BC", "BC-s1", "NC", "NC-s1", "README.md", "VMC",
                                                     "VMC-s1"]
    (study / "REPORT.md").write_text("# report 2\n")
    refused(both, capsys, "--report", "--replace")
    assert (rep / "REPORT.md").read_text() == "# report 1\n"
    assert main([*both, "--replace"]) == 0
    assert (rep / "REPORT.md").read_text() == "# report 2\n"
    assert sorted(os.listdir(tmp_path / "out")) == ["mod", "rep"]  # no .old, no .partial
    for extra in (rep / "figures" / "mine.png", mod / "VMC" / "notes.txt", mod / "extra" / "x.zip"):
        extra.parent.mkdir(exist_ok=True)
        extra.write_bytes(b"mine")
        before = snapshot(tmp_path)
        refused([*both, "--replace"], capsys, "not written by", extra.name)
        assert snapshot(tmp_path) == before
        extra.unlink()
    (mod / "extra").rmdir()
    before = snapshot(tmp_path)
    refused([str(study), "--models", str(rep), "--replace"], capsys, "--models", "--report")
    refused([str(study), "--report", str(mod), "--replace"], capsys, "--report", "--models")
    assert snapshot(tmp_path) == before


def test_siblings_old_and_partial_it_did_not_write_are_kept(study: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Item 2: ``out/rep.old/`` and ``out/mod.partial/`` holding someone's files: refused
    with or without ``--replace``, naming the folder, nothing written or removed (was:
    both deleted)."""
    out = tmp_path / "out"
    for sib in ("rep.old", "mod.partial"):
        (out / sib).mkdir(parents=True)
        (out / sib / "keep.txt").write_text("keep\n")
    (out / "x.partial").write_text("a file where publish would write its partial folder\n")
    before = snapshot(tmp_path)
    for extra in ([], ["--replace"]):
        refused([str(study), "--report", str(out / "rep"), "--models", str(out / "mod"), *extra], capsys,
                "rep.old", "nothing was written")
        refused([str(study), "--models", str(out / "mod"), *extra], capsys, "mod.partial")
        refused([str(study), "--models", str(out / "x"), *extra], capsys, "x.partial")
        assert snapshot(tmp_path) == before


def test_leftovers_of_an_interrupted_publish_are_removed(study: Path, tmp_path: Path) -> None:
    """What publish itself left behind when killed (its marker inside) is crash debris:
    ``DEST.partial`` and ``DEST.old`` are removed by the next publish."""
    out = tmp_path / "out"
    assert main([str(study), "--report", str(out / "a"), "--models", str(out / "b")]) == 0
    os.replace(out / "a", out / "rep.partial")  # killed before its partial was renamed into place
    os.replace(out / "b", out / "mod.old")  # killed after the old one was renamed aside
    shutil.rmtree(out / "rep.partial" / "figures")  # and before it wrote everything
    assert main([str(study), "--report", str(out / "rep"), "--models", str(out / "mod")]) == 0
    assert sorted(os.listdir(out)) == ["mod", "rep"]


def test_same_folder_for_report_and_models_is_refused(study: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Item 3: ``--report X --models X`` (or one inside the other), with or without
    ``--replace``: refused naming both flags, nothing written (was: exit 0, X holding
    only the models); an earlier publish at X is kept as it was."""
    x = tmp_path / "out" / "X"
    for extra in ([], ["--replace"]):
        for models in (x, x / "models", x.parent):
            refused([str(study), "--report", str(x), "--models", str(models), *extra], capsys,
                    "--report", "--models")
        assert sorted(os.listdir(tmp_path)) == ["S"]
    assert main([str(study), "--report", str(x)]) == 0
    before = snapshot(tmp_path)
    refused([str(study), "--report", str(x), "--models", str(x), "--replace"], capsys, "same folder")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("status", ["submitted", "failed", "pending", None])
def test_an_unfinished_study_writes_nothing(study: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            status: str | None) -> None:
    """Item 8: an unfinished task (or one absent from study.json): refused before anything
    is written, for the report as for the models, naming the task and saying nothing was
    written (was: the report written, then exit 2 on the models)."""
    st = json.loads((study / "study.json").read_text())
    if status is None:
        del st["tasks"]["fit-VMC-s1"]
    else:
        st["tasks"]["fit-VMC-s1"]["status"] = status
    (study / "study.json").write_text(json.dumps(st))
    rep, mod = tmp_path / "out" / "rep", tmp_path / "out" / "mod"
    before = snapshot(tmp_path)
    for argv in (["--report", str(rep), "--models", str(mod)], ["--report", str(rep)], ["--models", str(rep)],
                 ["--report", str(rep), "--models", str(rep)]):
        refused([str(study), *argv], capsys, f"fit-VMC-s1 is {status or 'absent'}")
        assert snapshot(tmp_path) == before and not (tmp_path / "out").exists()


def test_a_missing_source_file_is_found_before_anything_is_written(
        study: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Item 8: a file a finished task should hold is gone: named, nothing written (was:
    the report published and the models half-copied into ``mod.partial``)."""
    (study / "tasks" / "train-VMC-s1" / "vehicle.zip").unlink()
    rep, mod = tmp_path / "out" / "rep", tmp_path / "out" / "mod"
    refused([str(study), "--report", str(rep), "--models", str(mod)], capsys,
            str(study / "tasks" / "train-VMC-s1" / "vehicle.zip"), "nothing was written")
    assert not (tmp_path / "out").exists()


def test_bad_arguments_are_error_lines(study: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """No study there, a study.json that is not an object, ``--max-png-kb 0``: an
    ``error:`` line naming the file or the flag, nothing written."""
    rep = str(tmp_path / "out" / "rep")
    refused([str(tmp_path / "nothing"), "--report", rep], capsys, "study.json")
    refused([str(study), "--report", rep, "--max-png-kb", "0"], capsys, "--max-png-kb")
    (study / "study.json").write_text("[1, 2]")
    refused([str(study), "--report", rep], capsys, "study.json")
    assert not (tmp_path / "out").exists()


ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("folder,kind", [("docs/results/cqut", "report"), ("models/cqut", "models")])
def test_the_committed_cqut_folders_can_be_replaced(folder: str, kind: str) -> None:
    """Republishing CQUT with ``--replace`` must be allowed: the committed folders' markers
    (the command's name, ``fitting.study_publish``) are publish's own and list every file."""
    from fitting.study.publish_checks import _check_ours

    _check_ours(ROOT / folder, kind, folder)  # raises PublishError naming the folder otherwise
