"""The study with context (issue 31, deliverable 5): ``--train-context-k K`` makes every
training run observe the K nearest context pedestrians, the study's fits and evaluations roll
out each pair's own crowd, a data set without context tracks is refused by option before
anything starts, and a study without the option keeps its settings (and so its folder)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import standing_context_pairs, tiny_config

from data.canonical.load import load_set, make_set, write_set
from fitting.study.checks import StudyError, settings_from_args
from fitting.study.plan import plan, train_config
from fitting.study.run import build_parser
from fitting.study.tasks import evaluate_task
from training.sac.launch import train

GAP = 1.0  # m, bumper to the standing context pedestrian: below any stopping distance from 5 m/s


def _pairs(n: int = 6) -> list:
    """Pairs of 2 s, the vehicle at 5-8 m/s, a context pedestrian standing on the lane centre
    ``GAP`` m ahead of its bumper for the whole pair (braking at 5 m/s^2 from 5 m/s takes 2.5 m)."""
    return standing_context_pairs(n, 1, GAP, (5.0, 8.0), (12.0, 20.0), (-3.0, 3.0), (-4.0, -4.0))


@pytest.fixture(scope="module")
def sets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(with context, the same pairs without)."""
    d = tmp_path_factory.mktemp("sets")
    write_set(make_set(_pairs(), "synthetic", 0.1), d / "crowd.csv")
    write_set(load_set(d / "crowd.csv", context=False), d / "plain.csv")
    return d / "crowd.csv", d / "plain.csv"


def _settings(data: Path, *extra: str):  # type: ignore[no-untyped-def]
    return settings_from_args(build_parser().parse_args(
        ["--data", str(data), "--variants", "NC,VMC", "--profile", "smoke", "--out", "unused", *extra]))


def test_the_context_options_reach_every_training_run_and_a_study_without_them_keeps_its_settings(
        sets: tuple[Path, Path]) -> None:
    crowd, _ = sets
    st = _settings(crowd, "--train-context-k", "3", "--train-context-share", "0.25",
                   "--train-context-obstacles", "0.2")
    trains = [t for t in plan(st, Path("tasks")) if t.kind == "train"]
    cfgs = [train_config(t.settings) for t in trains]  # what train_task builds
    assert len(cfgs) == 2 and all(c.context_k == 3 and c.context_share == 0.25 for c in cfgs)
    assert all(c.context_obstacles == 0.2 for c in cfgs)
    plain = _settings(crowd)
    assert not {"context_k", "context_share"} & set(plain.train)  # older study folders stay the same study
    plain_trains = [t for t in plan(plain, Path("tasks")) if t.kind == "train"]
    assert all(train_config(t.settings).context_k == 0 for t in plain_trains)


def test_a_set_without_context_is_refused_by_its_option(sets: tuple[Path, Path]) -> None:
    crowd, plain = sets
    with pytest.raises(StudyError, match=f"--data {plain}.*no context tracks"):
        _settings(plain, "--train-context-k", "2")
    with pytest.raises(StudyError, match="--train-context-k must be >= 0"):
        _settings(crowd, "--train-context-k", "-1")
    with pytest.raises(StudyError, match=f"--eval-data other {plain}.*no context tracks"):
        _settings(crowd, "--train-context-k", "2", "--eval-data", f"other={plain}")
    with pytest.raises(StudyError, match="--train-context-share: needs --train-context-k"):
        _settings(crowd, "--train-context-share", "0.5")  # a share without K means nothing
    with pytest.raises(StudyError, match="--train-context-obstacles: needs --train-context-k"):
        _settings(crowd, "--train-context-obstacles", "0.2")
    with pytest.raises(StudyError, match=r"context_obstacles .* must be in \[0, 1\]"):
        _settings(crowd, "--train-context-k", "2", "--train-context-obstacles", "2")
    _settings(plain, "--eval-data", f"other={crowd}")  # without context any set is fine


def test_the_study_evaluation_of_a_context_run_replays_each_pairs_crowd(sets: tuple[Path, Path],
                                                                       tmp_path: Path) -> None:
    """Every pair has a pedestrian standing closer than the vehicle can stop: the study's
    evaluation of a run with context hits it in every rollout and says so."""
    crowd, _ = sets
    run = train(tiny_config(steps=96, data=str(crowd), context_k=2, context_share=1.0), tmp_path / "ctx")
    work = tmp_path / "eval"
    work.mkdir()
    evaluate_task(work, {"data": str(crowd), "seed": 0, "repeats": 1, "figures": False,
                         "models": {"VMC": {"run": str(run), "fit": None}}})
    details = json.loads((work / "table.json").read_text())["models"]["VMC"]["details"]
    assert details["rollouts"] == 6 and details["context_collision_share"] == 1.0
