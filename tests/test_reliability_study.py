"""The study driver (``python -m fitting.study``) under hostile but realistic input
(issue 30, items 4, 9-11, 13-15, 17, 19): a changed meta.json, truncated task files, a
report of an unfinished study, bad options, an unwritable ``--out``, SIGTERM, a
``--ray-address`` where something else listens, and the attempts of a retried training.

The finished smoke study of tests/test_study.py (conftest's ``smoke_study``: NC and VMC,
seed 0, 15 tasks) is the reference here too; the tests work on copies of it. Every
runtime is local, on 127.0.0.1, and started and ended by the process that needs it;
in-process calls replace ``init_ray`` so that a check
that does not happen shows as a failure, not as a Ray runtime started inside pytest."""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import SmokeStudy

from fitting.study import run as study
from fitting.study.run import main

pytestmark = pytest.mark.xdist_group("ray_study")  # one worker: the runs share 2 cores


@pytest.fixture(scope="module")
def smoke(smoke_study: SmokeStudy) -> SmokeStudy:
    return smoke_study


@pytest.fixture(scope="module")
def data(smoke: SmokeStudy) -> Path:
    return smoke.main


@pytest.fixture(scope="module")
def finished(smoke: SmokeStudy) -> Path:
    """S: the finished smoke study (its own local runtime, ended with the command)."""
    return smoke.out


def _argv(smoke: SmokeStudy, out: Path, *extra: str) -> list[str]:
    return smoke.argv(out, "--cpus", "2", *extra)


def _run(smoke: SmokeStudy, out: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(smoke.command(out, "--cpus", "2", *extra), capture_output=True, text=True,
                          timeout=timeout)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _without_later_stages(finished: Path, out: Path) -> int:
    """A copy of the finished study with its fits, evaluations and scores gone (as if they
    had never run): the trainings and BC are reused, the rest runs. Returns the tasks kept."""
    _copy(finished, out)
    for d in (out / "tasks").iterdir():
        if d.name.split("-")[0] in ("fit", "evaluate", "cv"):
            shutil.rmtree(d)
    return len(list((out / "tasks").glob("*/task.json")))


def _relocated(smoke: SmokeStudy, finished: Path, where: Path) -> tuple[SmokeStudy, Path]:
    """The smoke study's data set (CSV and meta.json) copied to ``where/data`` and the
    finished study without its later stages to ``where/S``, its study.json pointing at the
    copy: the same study on files this test may change (the reference's data set is the
    session's, read by the other study tests; a failure here must not leave it changed)."""
    (where / "data").mkdir(parents=True)
    main_csv = where / "data" / smoke.main.name
    for f in (smoke.main, smoke.main.with_name("main.meta.json")):
        shutil.copy2(f, where / "data" / f.name)
    s = where / "S"
    _without_later_stages(finished, s)
    sj = s / "study.json"
    sj.write_text(sj.read_text().replace(str(smoke.main.parent) + "/main.", str(main_csv.parent) + "/main."))
    return SmokeStudy(main_csv, smoke.other, smoke.out), s


def _tree(p: Path) -> dict[str, bytes]:
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


def _status(out: Path) -> dict[str, str]:
    return {k: r["status"] for k, r in json.loads((out / "study.json").read_text())["tasks"].items()}


@pytest.fixture
def no_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    """An in-process call must be refused before a Ray runtime would start."""
    def refuse(*a: Any, **k: Any) -> bool:
        raise AssertionError("Ray was started: the input was not refused first")
    monkeypatch.setattr(study, "init_ray", refuse)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], where: Path, *words: str) -> str:
    before = _tree(where) if where.exists() else None
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert (_tree(where) if where.exists() else None) == before, "something was written"
    return err


# --------------------------------------------------------------------------- item 4


def test_a_changed_meta_json_is_refused_naming_it(smoke: SmokeStudy, finished: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's case: fits, evaluations and scores removed, the site's lane width
    changed in the meta.json: the train tasks (made at the old width) must not be mixed
    with new fits; refused naming the file, as ``training.sac.run --resume`` does. (On a
    copy of the data set, so the study recorded in it is this one's.)"""
    smoke, s = _relocated(smoke, finished, tmp_path)
    assert main([*_argv(smoke, s), "--plan"]) == 0  # the copy is the same study
    assert "10 still to run" in capsys.readouterr().out
    meta = smoke.main.with_name("main.meta.json")
    original = meta.read_bytes()
    doc = json.loads(original)
    doc["site"]["lane_width"] = 3.0
    meta.write_text(json.dumps(doc))
    try:
        err = _refused([*_argv(smoke, s), "--plan"], capsys, s, str(meta), "changed")
        assert "nothing was written" in err
        before = _tree(s)
        r = _run(smoke, s, timeout=120)
        assert r.returncode == 2 and r.stderr.startswith("error:"), r.stderr[-3000:]
        assert str(meta) in r.stderr and "Traceback" not in r.stderr
        assert _tree(s) == before
    finally:
        meta.write_bytes(original)
    assert main([*_argv(smoke, s), "--plan"]) == 0  # the same file again: this study
    assert "10 still to run" in capsys.readouterr().out


# --------------------------------------------------------------------------- items 9, 10, 17


def test_truncated_task_json_and_table_json_are_named_and_run_again(smoke: SmokeStudy, finished: Path,
                                                                     tmp_path: Path) -> None:
    s = _copy(finished, tmp_path / "S")
    tj = s / "tasks" / "bc-s0-f0" / "task.json"
    table = s / "tasks" / "evaluate-other-s0" / "table.json"
    for f in (tj, table):
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    r = _run(smoke, s)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    assert str(tj) in r.stderr and str(table) in r.stderr, r.stderr[-3000:]
    st = json.loads((s / "study.json").read_text())
    status = {k: v["status"] for k, v in st["tasks"].items()}
    assert status.pop("bc-s0-f0") == "done" and status.pop("evaluate-other-s0") == "done"
    assert set(status.values()) == {"reused"}
    assert st["summary"]["done"] == 2
    assert json.loads((s / "results.json").read_text()) == json.loads((finished / "results.json").read_text())
    assert not list((s / "tasks").glob("*.partial"))


def test_a_finished_training_without_its_policies_is_named_and_runs_again(
        smoke: SmokeStudy, finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A study folder copied back without a training's zip (seen after a machine's shutdown):
    the plan names the file and counts the task as not finished; a run turns it back into an
    unfinished task (``.partial``, whose training then starts afresh), not a fit that fails."""
    from fitting.study import store as study_store

    s = _copy(finished, tmp_path / "S")
    train_id = next(p.name for p in sorted((s / "tasks").iterdir()) if p.name.startswith("train-"))
    zip_file = s / "tasks" / train_id / "vehicle.zip"
    zip_file.unlink()
    assert main([*_argv(smoke, s), "--plan"]) == 0
    out = capsys.readouterr()
    assert f"{zip_file}: missing" in out.err and "1 still to run" in out.out, out
    study_store.repair(s / "tasks", [train_id], write=True)
    assert (s / "tasks" / f"{train_id}.partial" / "pedestrian.zip").is_file()
    assert not (s / "tasks" / train_id).exists()


class _FakeTrainer:
    """What a study's train task reads of a finished ``Trainer``, without training."""
    env_steps = 600

    def run(self) -> str:
        return "steps"

    def grad_steps(self) -> int:
        return 400


def test_a_training_whose_checkpoints_lack_a_file_starts_again(data: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Its checkpoint's state but not its buffers came back: every retry of the resume failed
    naming the file; the study's task starts the run from step 0 instead (a note says so)."""
    from fitting.study import store as study_store
    from fitting.study import tasks as study_tasks
    from fitting.study.profiles import profile_defaults
    from training.runfolder.checkpoint import NoWholeCheckpoint

    def resume_run(work: Path) -> _FakeTrainer:
        raise NoWholeCheckpoint(f"--resume {work}: no whole checkpoint (pedestrian_buffer.pkl: missing)")

    started: list[list[str]] = []

    def start_run(cfg: Any, work: Path) -> _FakeTrainer:
        started.append(sorted(p.name for p in work.iterdir()))
        return _FakeTrainer()

    monkeypatch.setattr(study_tasks, "resume_run", resume_run)
    monkeypatch.setattr(study_tasks, "start_run", start_run)
    tasks = tmp_path / "tasks"
    ck = tasks / "train-NC-s0.partial" / "checkpoint"
    ck.mkdir(parents=True)
    (ck / "state.pkl").write_bytes(b"state")
    s = {"variant": "NC", "seed": 0, "data": str(data), "train": profile_defaults("smoke")["train"]}
    doc = study_store.execute(str(tasks), "train-NC-s0", "train", s)
    assert started == [[]]  # from an emptied folder
    assert doc["result"]["resumed"] is False and doc["result"]["env_steps"] == 600


def test_report_only_with_a_task_missing_names_it(smoke: SmokeStudy, finished: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """``rm -rf S/tasks/evaluate-other-s0`` of a study marked done: the report is written
    from what exists, the task is named as missing, study.json stays as it is."""
    s = _copy(finished, tmp_path / "S")
    shutil.rmtree(s / "tasks" / "evaluate-other-s0")
    sj = (s / "study.json").read_bytes()
    assert main([*_argv(smoke, s), "--report-only"]) == 1
    err = capsys.readouterr().err
    assert "evaluate-other-s0" in err and "Traceback" not in err, err
    res = json.loads((s / "results.json").read_text())
    assert res["incomplete"] == ["evaluate-other-s0"]
    assert res["eval_data"]["other"] == {"models": {}, "real_outcomes": {}}  # its only evaluation
    assert res["models"] == json.loads((finished / "results.json").read_text())["models"]  # the rest kept
    line = next(ln for ln in (s / "REPORT.md").read_text().splitlines() if ln.startswith("**Incomplete"))
    assert "not finished" in line and "evaluate-other-s0" in line and "failed" not in line
    assert (s / "study.json").read_bytes() == sj


def test_report_of_an_interrupted_study_says_not_finished(smoke: SmokeStudy, finished: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    s = _copy(finished, tmp_path / "S")
    st = json.loads((s / "study.json").read_text())
    for tid in ("cv-s0-f0", "evaluate-other-s0"):  # left running by an interrupted driver
        st["tasks"][tid]["status"] = "submitted"
        shutil.rmtree(s / "tasks" / tid)
    st["tasks"]["cv-s0-f1"]["status"] = "failed"
    st["tasks"]["cv-s0-f1"]["error"] = "RuntimeError: boom"
    (s / "study.json").write_text(json.dumps(st))
    main([*_argv(smoke, s), "--report-only"])
    report = (s / "REPORT.md").read_text()
    assert "failed or were skipped" not in report
    line = next(ln for ln in report.splitlines() if ln.startswith("**Incomplete"))
    assert "not finished" in line and "cv-s0-f0, evaluate-other-s0" in line
    assert "failed: cv-s0-f1" in line
    assert "python -m fitting.study" in line  # how to continue


# --------------------------------------------------------------------------- items 11, 13


BAD_OPTIONS = [  # (extra argv, the words the error must hold); --plan first: no Ray either way
    (["--seeds=-1", "--plan"], "--seeds"),
    (["--seeds=-1"], "--seeds"),
    (["--seeds", "0,4294967296"], "--seeds"),
    (["--seeds", "0,x"], "--seeds"),
    (["--folds", "1"], "--folds"),
    (["--iters", "0"], "--iters"),
    (["--iters", "-3", "--initial", "-3"], "--iters"),
    (["--initial", "0"], "--initial"),
    (["--repeats", "0"], "--repeats"),
    (["--cpus", "0"], "--cpus"),
    (["--cpus", "-2", "--plan"], "--cpus"),
    (["--train-steps", "0"], "--train-steps"),
    (["--train-batch-size", "-1"], "--train-batch-size"),
    (["--ray-address", "nohost"], "--ray-address"),
]


@pytest.mark.parametrize("extra,words", BAD_OPTIONS, ids=[" ".join(e) for e, _ in BAD_OPTIONS])
def test_every_option_is_checked_before_anything(smoke: SmokeStudy, tmp_path: Path, no_ray: None,
                                                 capsys: pytest.CaptureFixture[str], extra: list[str],
                                                 words: str) -> None:
    out = tmp_path / "o"
    _refused([*_argv(smoke, out), *extra], capsys, out, words)
    assert not out.exists()


def test_unwritable_out_is_named_before_ray_starts(smoke: SmokeStudy, tmp_path: Path, no_ray: None,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    import os

    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    # as root every folder is writable: simulate os.access's answer for ro
    monkeypatch.setattr(os, "access", lambda p, m, **k: False if Path(p) == ro else real(p, m, **k))
    for out in (ro / "study", ro / "a" / "b"):
        _refused(_argv(smoke, out), capsys, ro, f"--out {out}", "not writable")
    assert list(ro.iterdir()) == []


# --------------------------------------------------------------------------- item 14


def test_sigterm_stops_the_driver_with_a_resume_hint(smoke: SmokeStudy, finished: Path,
                                                     tmp_path: Path) -> None:
    """SIGTERM once a task has finished in this invocation: exit 130 with the command to
    continue, every task's status true to what is on disk, and the continued study equals
    the uninterrupted one. (It starts from the reference's trainings, so that the signal
    lands among fits and evaluations without training the runs again.)"""
    out = tmp_path / "T"
    kept = _without_later_stages(finished, out)
    p = subprocess.Popen(smoke.command(out, "--cpus", "2"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while len(list((out / "tasks").glob("*/task.json"))) < kept + 1:
            assert p.poll() is None and time.monotonic() < deadline, "study ended before the signal"
            time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "some task failed" not in err, err[-3000:]
    assert "continue with: python -m fitting.study" in err, err[-3000:]
    status = _status(out)
    assert "submitted" not in status.values() and "failed" not in status.values(), status
    for tid, s in status.items():
        on_disk = (out / "tasks" / tid / "task.json").is_file()
        assert (s in ("done", "reused")) == on_disk, (tid, s)
        if not on_disk:
            assert s == "interrupted", (tid, s)
    assert "interrupted" in status.values() and "done" in status.values()
    assert sum(s == "reused" for s in status.values()) == kept
    report = (out / "REPORT.md").read_text()
    assert "failed or were skipped" not in report and "not finished" in report
    time.sleep(2)  # the local runtime's workers went with the driver's shutdown
    r = _run(smoke, out)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (json.loads((out / "results.json").read_text())
            == json.loads((finished / "results.json").read_text()))


# --------------------------------------------------------------------------- item 15


class _Listener:
    """Something that is not Ray on a port of 127.0.0.1: silent, an HTTP server, or one
    that hangs up at once."""

    def __init__(self, kind: str) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = int(self.sock.getsockname()[1])
        self.kind = kind
        self.conns: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            if self.kind == "http":
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
            if self.kind == "close":
                c.close()
            else:
                self.conns.append(c)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.fixture(params=["silent", "http", "close"])
def listener(request: pytest.FixtureRequest) -> Iterator[_Listener]:
    li = _Listener(request.param)
    yield li
    li.close()


def test_ray_address_of_something_else_is_refused_naming_it(smoke: SmokeStudy, tmp_path: Path, no_ray: None,
                                                            listener: _Listener,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    addr = f"127.0.0.1:{listener.port}"
    t0 = time.monotonic()
    _refused([*_argv(smoke, out), "--ray-address", addr], capsys, out, f"--ray-address {addr}",
             "not a Ray head node")
    assert time.monotonic() - t0 < 15
    assert not out.exists()


# --------------------------------------------------------------------------- item 19


def test_attempts_of_a_train_task_count_every_start(data: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A training that fails after the task cleared its folder, then succeeds: attempts
    1 while it failed, 2 in task.json (the task's wipe used to reset the count)."""
    from fitting.study import store as study_store
    from fitting.study import tasks as study_tasks
    from fitting.study.profiles import profile_defaults

    calls: list[int] = []

    def start_run(cfg: Any, work: Path) -> _FakeTrainer:
        calls.append(1)
        (work / "progress.csv").write_text("step\n")
        if len(calls) == 1:
            raise RuntimeError("the worker died")
        return _FakeTrainer()

    monkeypatch.setattr(study_tasks, "start_run", start_run)
    tasks = tmp_path / "tasks"
    s = {"variant": "NC", "seed": 0, "data": str(data), "train": profile_defaults("smoke")["train"]}
    with pytest.raises(RuntimeError, match="the worker died"):
        study_store.execute(str(tasks), "train-NC-s0", "train", s)
    assert study_store.attempts_so_far(tasks, "train-NC-s0") == 1
    doc = study_store.execute(str(tasks), "train-NC-s0", "train", s)
    assert doc["attempts"] == 2
    assert json.loads((tasks / "train-NC-s0" / "task.json").read_text())["attempts"] == 2
    assert sorted(p.name for p in tasks.iterdir()) == ["train-NC-s0"]  # nothing left beside it
