"""``python -m fitting.study`` end to end on a real Ray runtime: a local one and a head
node started here on 127.0.0.1; a SIGKILLed driver continues to the same results; bad
input is refused with nothing written; BC's folds never train on a validation pair."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SmokeStudy, random_crossings

from data.canonical.load import Pair, make_set, write_set
from fitting.study.run import main

DT = 0.1  # s
# One xdist worker runs this module and tests/test_reliability_study.py (pyproject: --dist
# loadgroup), so the reference study (conftest's smoke_study) and the head node are made once.
pytestmark = pytest.mark.xdist_group("ray_study")
MODEL_KEYS = {"NLL", "NLL_sd", "ADE", "ADE_sd", "FDE", "FDE_sd", "agreement", "features", "population"}


@pytest.fixture(scope="module")
def data(smoke_study: SmokeStudy) -> tuple[Path, Path]:
    return smoke_study.main, smoke_study.other


@pytest.fixture(scope="module")
def local_run(smoke_study: SmokeStudy) -> Path:
    """The uninterrupted reference: its own local runtime (ray.init num_cpus=2, no dashboard)."""
    return smoke_study.out


def _args(data: tuple[Path, Path], out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "fitting.study", "--data", str(data[0]), "--variants", "NC,VMC",
            "--profile", "smoke", "--eval-data", f"other={data[1]}", "--out", str(out), *extra]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def head_node():  # type: ignore[no-untyped-def]
    """A Ray head node on 127.0.0.1 as this test's child, in its own process group."""
    port = _free_port()
    ray_bin = str(Path(sys.executable).parent / "ray")
    p = subprocess.Popen([ray_bin, "start", "--head", "--block", "--node-ip-address=127.0.0.1",
                          f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
                          "--disable-usage-stats"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert p.poll() is None and time.monotonic() < deadline, "ray head node did not start"
                time.sleep(0.5)
        time.sleep(3)  # the GCS listens before the raylet has registered
        yield f"127.0.0.1:{port}"
    finally:
        for sig, wait in ((signal.SIGTERM, 5), (signal.SIGKILL, 10)):
            try:
                os.killpg(p.pid, sig)
                p.wait(timeout=wait)
                break
            except ProcessLookupError:
                break
            except subprocess.TimeoutExpired:
                continue


def _results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def test_smoke_results_have_every_key(local_run: Path) -> None:
    res = _results(local_run)
    assert set(res["models"]) == {"replay", "BC", "NC", "VMC"}
    for m in res["models"].values():
        assert MODEL_KEYS <= set(m)
        assert m["NLL_sd"] is None  # one seed: no sd (null, not a made-up 0)
        assert set(next(iter(m["features"].values()))) == {"NLL", "bounded_NLL", "KS"}
        # the bounded NLL floors the density, so it never exceeds the paper's forward NLL
        assert m["bounded_NLL"] <= m["NLL"] + 1e-9
    assert len(res["models"]["VMC"]["population"]["seed0"]) == 8  # VMC's fitted (mu, sigma) pairs
    assert res["models"]["NC"]["population"] == {"seed0": {}}  # NC has no non-policy parameter
    assert res["models"]["replay"]["ADE"] == 0.0
    folds = res["folds"]
    assert {"per_fold", "mean", "sd", "ranking", "rankings_agree"} <= set(folds)
    assert len(folds["per_fold"]) == 2
    for f in folds["per_fold"]:
        assert f["ranking"] == sorted(f["validation_nll"], key=f["validation_nll"].get)
    assert set(res["eval_data"]) == {"other"}
    for m in res["eval_data"]["other"]["models"].values():
        assert MODEL_KEYS <= set(m)
    assert {f["finding"].split(" (")[0] for f in res["findings"]} >= {"VMC has the lowest NLL"}
    assert res["incomplete"] == []
    report = (local_run / "REPORT.md").read_text()
    assert "Leeds" in report and "fold 1 ranking" in report
    for fig in ("reward_curves.png", "distributions.png", "gaze_arrows.png"):
        assert (local_run / "figures" / fig).stat().st_size > 1000
        assert f"figures/{fig}" in report
    st = json.loads((local_run / "study.json").read_text())
    assert all(r["status"] == "done" and r["cpu_s"] > 0 for r in st["tasks"].values())
    assert st["ray"]["cpus"] == 2


def test_killed_driver_on_a_head_node_continues_to_the_local_results(data, head_node, local_run,  # type: ignore[no-untyped-def]
                                                                     tmp_path: Path) -> None:
    """A study on a head node started here, its driver SIGKILLed after two tasks, then run
    again: the finished tasks are reused, the rest run on the head node, and the results
    equal the uninterrupted local study's (a head node and a local runtime agree, and a
    killed driver loses nothing)."""
    out = tmp_path / "killed"
    args = [*_args(data, out), "--ray-address", head_node]
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    tasks = out / "tasks"
    finished: list[Path] = []
    while not finished or len(finished) < 2:
        assert p.poll() is None and time.monotonic() < deadline, "study ended before it could be killed"
        finished = [d for d in tasks.glob("*") if (d / "task.json").is_file()] if tasks.is_dir() else []
        time.sleep(0.2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    before = {d.name: (d / "task.json").read_bytes()
              for d in tasks.glob("*") if (d / "task.json").is_file()}
    time.sleep(3)  # Ray ends the dead driver's workers when it notices the job is gone
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    st = json.loads((out / "study.json").read_text())
    assert st["invocations"] == 2 and st["ray"]["address"] == head_node
    for tid, blob in before.items():
        assert st["tasks"][tid]["status"] == "reused", tid
        assert (tasks / tid / "task.json").read_bytes() == blob  # not run again
    assert any(rec["status"] == "done" for rec in st["tasks"].values())  # the rest ran now
    assert not list(tasks.glob("*.partial"))
    assert _results(out) == _results(local_run)


def test_a_failing_task_is_retried_reported_and_its_dependants_skipped(head_node,  # type: ignore[no-untyped-def]
                                                                        tmp_path: Path) -> None:
    """Data sampled at 0.2 s: training (start states only) and BC (at the data's dt) work,
    but no 0.1 s policy can be fitted to it: each fit fails on every attempt, the
    evaluation and the scoring that need the fits are skipped, the rest finishes."""
    from fitting.study.graph import TASK_RETRIES

    coarse = random_crossings(tmp_path / "coarse.csv", 8, 2, dt=0.2)
    out = tmp_path / "fail"
    r = subprocess.run([sys.executable, "-m", "fitting.study", "--data", str(coarse), "--variants", "NC",
                        "--profile", "smoke", "--ray-address", head_node, "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr[-3000:]
    st = json.loads((out / "study.json").read_text())
    status = {k: t["status"] for k, t in st["tasks"].items()}
    assert {k for k, v in status.items() if v == "done"} == {"train-NC-s0", "bc-s0", "bc-s0-f0", "bc-s0-f1"}
    for k in ("fit-NC-s0", "fit-NC-s0-f0", "fit-NC-s0-f1"):
        assert status[k] == "failed" and "dt" in st["tasks"][k]["error"]
        assert st["tasks"][k]["attempts"] == 1 + TASK_RETRIES
    assert {k for k, v in status.items() if v == "skipped"} == {"evaluate-data-s0", "cv-s0-f0", "cv-s0-f1"}
    assert "fit-NC-s0" in r.stderr
    res = _results(out)
    assert res["models"] == {} and "cv-s0-f0" in res["incomplete"]
    assert "Incomplete" in (out / "REPORT.md").read_text()


# --------------------------------------------------------------------------- bad input


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], out: Path, words: str) -> None:
    existed = sorted(out.rglob("*")) if out.exists() else None
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and words in err, err
    assert (sorted(out.rglob("*")) if out.exists() else None) == existed  # nothing written


def test_bad_input_is_refused_and_nothing_written(data, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "o"
    base = ["--data", str(data[0]), "--profile", "smoke", "--out", str(out)]
    _refused([*base, "--variants", "NC,XYZ"], capsys, out, "--variants")
    _refused([*base, "--variants", "NC,NC"], capsys, out, "--variants")
    _refused(["--data", str(tmp_path / "missing.csv"), "--out", str(out)], capsys, out, "missing.csv")
    _refused([*base, "--ray-address", f"127.0.0.1:{_free_port()}"], capsys, out, "--ray-address")
    _refused([*base, "--eval-data", f"x={tmp_path / 'nope.csv'}"], capsys, out, "nope.csv")
    out.mkdir()
    (out / "notes.txt").write_text("someone's work")
    _refused(base, capsys, out, "holds no study")


def test_plan_counts_the_tasks_of_each_profile(data, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Per seed: a run per variant, BC on all pairs and per fold, a fit per variant on all
    pairs and per fold, an evaluation per data set, a score per fold."""
    out = tmp_path / "o"
    for profile, extra, total, counts in (
            ("smoke", [], 22, "train 4, bc 3, fit 12, evaluate 1, cv 2"),
            ("quick", [], 56, "train 8, bc 8, fit 32, evaluate 2, cv 6"),
            ("paper", ["--eval-data", f"other={data[1]}"], 87, "train 12, bc 12, fit 48, evaluate 6, cv 9")):
        assert main(["--data", str(data[0]), "--profile", profile, *extra, "--out", str(out), "--plan"]) == 0
        assert f"{total} tasks ({counts})" in capsys.readouterr().out
    assert not out.exists()


def test_a_changed_setting_is_refused_by_name(data, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from fitting.study.run import FORMAT, build_parser, settings_from_args
    from pedmujoco.tools.atomic import atomic_write_json

    out = tmp_path / "o"
    argv = _args(data, out)[3:]
    st = settings_from_args(build_parser().parse_args(argv))
    atomic_write_json(out / "study.json", {"format": FORMAT, "settings": st.to_dict(), "tasks": {}})
    _refused([*argv, "--iters", "5"], capsys, out, "iters: 4 in")
    _refused([*argv, "--seeds", "0,1"], capsys, out, "seeds: [0] in")
    _refused([*argv, "--initial-belief", "paper"], capsys, out, "train:")
    assert main([*argv, "--plan"]) == 0  # the same settings are this study: accepted


def test_the_initial_belief_reaches_every_training_run_of_the_study(data) -> None:  # type: ignore[no-untyped-def]
    from fitting.study.plan import plan
    from fitting.study.run import build_parser, settings_from_args
    from fitting.study.tasks import train_config

    argv = [*_args(data, Path("unused"))[3:], "--initial-belief", "paper"]
    trains = [t for t in plan(settings_from_args(build_parser().parse_args(argv)), Path("tasks"))
              if t.kind == "train"]
    assert trains and all(t.settings["train"]["initial_belief"] == "paper" for t in trains)
    assert train_config(trains[0].settings).initial_belief == "paper"  # what train_task builds
    default = settings_from_args(build_parser().parse_args(_args(data, Path("unused"))[3:]))
    assert "initial_belief" not in default.train  # older studies keep their settings


def test_the_training_schedule_is_a_setting_of_the_study(data, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The quick profile spells its schedule and tau out, so a study folder made with other
    ones is refused by name instead of mixing runs of both; with --train-batch-size 512
    --train-gradient-steps 2 --train-tau 0.02 a study builds the runs of the DUT study
    made with issue 16's schedule."""
    from fitting.study.plan import plan
    from fitting.study.run import FORMAT, build_parser, settings_from_args
    from fitting.study.tasks import train_config
    from pedmujoco.tools.atomic import atomic_write_json
    from training.settings.config import TrainConfig

    def run_cfg(argv: list[str]) -> TrainConfig:
        t = next(t for t in plan(settings_from_args(build_parser().parse_args(argv)), Path("tasks"))
                 if t.kind == "train")
        return train_config(t.settings)

    def schedule(c: TrainConfig) -> tuple[int, int, float]:
        return c.batch_size, c.gradient_steps, c.tau

    out = tmp_path / "o"
    quick = ["--data", str(data[0]), "--variants", "NC", "--profile", "quick", "--out", str(out)]
    other = ["--train-batch-size", "512", "--train-gradient-steps", "2", "--train-tau", "0.02"]
    assert schedule(run_cfg(quick)) == (256, 4, 0.005)  # issue 27: what converged on CQUT
    assert schedule(run_cfg([*quick, *other])) == (512, 2, 0.02)  # the DUT study of issue 16
    for keys in (("batch_size", "gradient_steps", "tau"), ("tau",)):  # study.json before each change
        st = settings_from_args(build_parser().parse_args(quick)).to_dict()
        for k in keys:
            st["train"].pop(k)
        atomic_write_json(out / "study.json", {"format": FORMAT, "settings": st, "tasks": {}})
        _refused(quick, capsys, out, "train:")
    _refused([*quick, "--train-gradient-steps", "0"], capsys, out, "--train-gradient-steps")
    _refused([*quick, "--train-tau", "0"], capsys, out, "--train-tau")


# --------------------------------------------------------------------------- BC folds


def test_bc_fold_never_trains_on_a_validation_pair(tmp_path: Path) -> None:
    """Changing only the validation pairs leaves the fold's nets bit-identical; changing a
    training pair does not (so the comparison can fail)."""
    import torch

    from data.canonical.load import load_set
    from data.derived.splits import kfold_pairs
    from fitting.study.tasks import bc_task

    path = random_crossings(tmp_path / "d.csv", 6, 3)
    s = load_set(path)
    fold = kfold_pairs(s, 2, seed=0)[0]
    val = {p.pair_id for p in fold.test}

    def with_changed(ids: set[str], name: str) -> Path:
        pairs = []
        for p in s.pairs:
            if p.pair_id in ids:
                p = Pair(p.pair_id, p.source, p.dt, p.site, p.t, ped_x=p.ped_x + 0.7, ped_y=p.ped_y,
                         ped_speed=p.ped_speed * 1.3, ped_heading=p.ped_heading, veh_x=p.veh_x,
                         veh_y=p.veh_y, veh_speed=p.veh_speed, veh_heading=p.veh_heading, meta=p.meta)
            pairs.append(p)
        out = tmp_path / name
        write_set(make_set(pairs, "synthetic", DT), out)
        return out

    def weights(csv: Path) -> tuple[list[str], dict]:
        work = tmp_path / f"bc_{csv.stem}"
        work.mkdir()
        r = bc_task(work, {"seed": 0, "data": str(csv), "ped_epochs": 5, "veh_epochs": 5, "fold": 0,
                           "folds": 2, "fold_seed": 0})
        return r["train_pairs"], torch.load(work / "bc_state.pt", weights_only=True)

    train_ids, w0 = weights(path)
    assert set(train_ids) == {p.pair_id for p in fold.train} and not set(train_ids) & val
    _, w_val = weights(with_changed(val, "val_changed.csv"))
    _, w_train = weights(with_changed({fold.train[0].pair_id}, "train_changed.csv"))
    same = lambda a, b: all(torch.equal(a[k][n], b[k][n]) for k in a for n in a[k])  # noqa: E731
    assert same(w0, w_val)
    assert not same(w0, w_train)


def test_published_models_reproduce_the_study_evaluation(data, local_run: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """fitting.study.publish copies the models the report was made from; loading them with
    ``fitting.evaluate --model VMC=... --fit VMC=.../result.json`` gives the study's numbers
    (same seed and repeats), and no replay buffer is published."""
    from fitting.evaluate import main as evaluate_main
    from fitting.study.publish import main as publish_main

    rep, mod = tmp_path / "docs" / "results" / "x", tmp_path / "models" / "x"
    assert publish_main([str(local_run), "--report", str(rep), "--models", str(mod)]) == 0
    assert json.loads((rep / "results.json").read_text()) == _results(local_run)
    # every figure fitting.evaluate drew is in the report, the per-model ones included
    assert {"reward_curves.png", "trajectories_VMC.png", "trajectories_BC.png"} <= {
        p.name for p in (rep / "figures").iterdir()}
    assert sorted(p.name for p in mod.iterdir()) == ["BC", "NC", "README.md", "VMC"]
    assert not list(mod.rglob("*replay_buffer*")) and not list(mod.rglob("checkpoint"))
    ev = tmp_path / "ev"
    assert evaluate_main(["--data", str(data[0]), "--model", f"VMC={mod / 'VMC'}",
                          "--fit", f"VMC={mod / 'VMC' / 'result.json'}", "--model", f"BC={mod / 'BC'}",
                          "--repeats", "1", "--seed", "0", "--no-figures", "--out", str(ev)]) == 0
    got = json.loads((ev / "table.json").read_text())["models"]
    study = json.loads((local_run / "tasks" / "evaluate-data-s0" / "table.json").read_text())["models"]
    for m in ("VMC", "BC"):
        assert got[m]["NLL"] == pytest.approx(study[m]["NLL"], rel=1e-9)
        assert got[m]["ADE"] == pytest.approx(study[m]["ADE"], rel=1e-9)
    # a second publish into the same place is refused without --replace, nothing touched
    before = (mod / "VMC" / "result.json").read_bytes()
    assert publish_main([str(local_run), "--models", str(mod)]) == 2
    assert (mod / "VMC" / "result.json").read_bytes() == before
    assert publish_main([str(local_run), "--models", str(mod), "--replace"]) == 0
    assert not (mod.parent / "x.old").exists() and not (mod.parent / "x.partial").exists()


def test_publishing_an_unfinished_study_names_the_task(local_run: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    import shutil as _sh

    from fitting.study.publish import main as publish_main
    broken = tmp_path / "study"
    _sh.copytree(local_run, broken)
    st = json.loads((broken / "study.json").read_text())
    st["tasks"]["fit-VMC-s0"]["status"] = "failed"
    (broken / "study.json").write_text(json.dumps(st))
    assert publish_main([str(broken), "--models", str(tmp_path / "m")]) == 2
    assert "fit-VMC-s0 is failed" in capsys.readouterr().err
    assert not (tmp_path / "m").exists() and not (tmp_path / "m.partial").exists()


def test_report_only_rewrites_the_report_and_leaves_study_json(data, local_run: Path, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """``--report-only`` rebuilds results.json and REPORT.md from the finished tasks (as a
    newer report writer would), runs no task and keeps study.json's statuses and timings."""
    import shutil as _sh

    out = tmp_path / "copy"
    _sh.copytree(local_run, out)
    study_before = (out / "study.json").read_bytes()
    (out / "results.json").unlink()
    (out / "REPORT.md").unlink()
    argv = _args(data, out, "--report-only")[3:]  # without "python -m fitting.study"
    assert main(argv) == 0
    assert _results(out) == _results(local_run)
    assert (out / "REPORT.md").read_text() == (local_run / "REPORT.md").read_text()
    assert (out / "study.json").read_bytes() == study_before
    assert main(_args(data, tmp_path / "none", "--report-only")[3:]) == 2  # no study there


# --------------------------------------------------------------------------- convergence (issue 27)


def test_the_report_shows_every_training_runs_final_success(local_run: Path) -> None:
    """results.json's training table holds each run's last evaluation success (eval.csv), and
    REPORT.md marks each run below 0.9 as unconverged (the smoke runs are: 600 steps)."""
    import csv

    from fitting.study.results import CONVERGED

    res = json.loads((local_run / "results.json").read_text())
    report = (local_run / "REPORT.md").read_text()
    trains = sorted(p.name for p in (local_run / "tasks").iterdir() if p.name.startswith("train-"))
    assert trains and sorted(res["training"]) == trains
    for tid in trains:
        with open(local_run / "tasks" / tid / "eval.csv", newline="") as f:
            last = list(csv.DictReader(f))[-1]
        row = res["training"][tid]
        assert row["final_success"] == pytest.approx(float(last["success_rate"]))
        assert row["converged"] == (float(last["success_rate"]) >= CONVERGED)
        line = next(ln for ln in report.splitlines() if ln.startswith(f"| {tid} |"))
        assert ("unconverged" in line) == (not row["converged"])


def test_the_objective_and_the_stop_rule_are_settings_of_the_study(data, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The quick profile spells the time preference and the stop at 95 % success out, so a
    study folder made before issue 27 is refused by name; the options rebuild its runs."""
    from fitting.study.plan import plan, train_config
    from fitting.study.run import FORMAT, build_parser, settings_from_args
    from pedmujoco.tools.atomic import atomic_write_json

    def run_cfg(argv: list[str]):  # type: ignore[no-untyped-def]
        t = next(t for t in plan(settings_from_args(build_parser().parse_args(argv)), Path("tasks"))
                 if t.kind == "train")
        return train_config(t.settings)

    out = tmp_path / "o"
    quick = ["--data", str(data[0]), "--variants", "NC", "--profile", "quick", "--out", str(out)]
    new = run_cfg(quick)
    assert new.stop_success == 0.95 and new.time_preference != "discounted"
    old = run_cfg([*quick, "--train-time-preference", "discounted", "--train-stop-success", "0",
                   "--train-steps", "150000"])
    assert (old.time_preference, old.stop_success, old.steps) == ("discounted", 0.0, 150_000)
    st = settings_from_args(build_parser().parse_args(quick)).to_dict()
    for k in ("time_preference", "stop_success"):  # study.json before issue 27
        st["train"].pop(k)
    atomic_write_json(out / "study.json", {"format": FORMAT, "settings": st, "tasks": {}})
    _refused(quick, capsys, out, "train:")
    _refused([*quick, "--train-stop-success", "1.5"], capsys, out, "--train-stop-success")
