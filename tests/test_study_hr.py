"""The human regulariser in the study (issue 32), without Ray: the sweep's tasks and their
dependencies in the plan (a pure function), lambda*'s pick on synthetic validation scores,
and the options refused by name; a study without ``_hr`` models is the study before them."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import pytest
from conftest import random_crossings

from fitting.study import hr_sweep as hr
from fitting.study.checks import StudyError, check_out, settings_from_args
from fitting.study.plan import Task, count_by_stage, plan, train_config
from fitting.study.profiles import StudySettings, profile_defaults
from fitting.study.run import FORMAT, build_parser
from pedmujoco.tools.atomic import atomic_write_json

TASKS = Path("/d/out/tasks")
T = str(TASKS)
PAPER4 = ("NC", "MC", "VC", "VMC")
HR4 = tuple(f"{v}_hr" for v in PAPER4)
FIVE = [0.0, 0.01, 0.03, 0.1, 0.3]

#: sha256 of the plan (every task's id, kind, settings, deps, in order) and of the settings
#: (``StudySettings.to_dict``) of :func:`_settings` for each profile, made with the code of
#: commit 3eb35b0 (main before the sweep): a study without ``_hr`` models plans exactly those
#: tasks and keeps exactly those settings, so its folder and results.json stay the same study.
TODAY = {"smoke": ("92b50760d5d2928cfcf205dc405020cb3d9d8ac3f67b2f264bd471910d26c33c",
                   "ae6c92884d8f2907b2c999e510222a774a0e952ceba931331c628eaae073576a"),
         "quick": ("5de5026b2ef7c7fe9641a604cb1082ee387471c9e489bf5c1c62300150975cad",
                   "3719e444b89d867bec3b4a725314328f2ea0695778715e3520d0bf0fe0ef6e7d"),
         "paper": ("79b6b7e2d021ebcabc2d8ff15d3c8c1ddce680a70a56d56b058eca4d47b13599",
                   "35b34422a7676a86f335c89e1e9d6883379d6b153fb3bb257b8966e4ceaad3a8")}


OTHER = (("other", "/d/other.csv", "b" * 64),)


def _settings(profile: str, variants: tuple[str, ...] = PAPER4, hr_: dict[str, Any] | None = None,
              evals: tuple[tuple[str, str, str], ...] = OTHER, before_warmup: bool = False) -> StudySettings:
    """``before_warmup``: the quick profile's training settings as they were before its
    ``warmup`` entry (2026-12-24, a later and deliberate change of the profile)."""
    d = profile_defaults(profile)
    if before_warmup:
        d["train"] = {k: v for k, v in d["train"].items() if k != "warmup"}
    return StudySettings(data="/d/main.csv", data_sha256="a" * 64, profile=profile, variants=variants,
                         seeds=tuple(d["seeds"]), folds=d["folds"], iters=d["iters"], initial=d["initial"],
                         repeats=d["repeats"], eval_repeats=d["eval_repeats"],
                         bc_ped_epochs=d["bc_ped_epochs"], bc_veh_epochs=d["bc_veh_epochs"], train=d["train"],
                         eval_data=evals, hr=hr_ or {})


def _digest(x: Any) -> str:
    return hashlib.sha256(json.dumps(x, sort_keys=True).encode()).hexdigest()


def _hr_plan(bc: dict[str, str] | None = None) -> dict[str, Task]:
    st = _settings("quick", PAPER4 + HR4, {"lambdas": FIVE, "sweep_variant": "VMC", "bc": bc}, evals=())
    tasks = plan(st, TASKS)
    placed: set[str] = set()
    for t in tasks:  # the graph's submission order: a task after everything it reads
        assert set(t.deps) <= placed, (t.id, set(t.deps) - placed)
        placed.add(t.id)
    assert len(placed) == len(tasks)  # ids unique
    return {t.id: t for t in tasks}


# --------------------------------------------------------------------------- plan


def test_without_hr_models_the_plan_and_the_settings_are_the_ones_before_the_sweep() -> None:
    for profile, (plan_sha, settings_sha) in TODAY.items():
        st = _settings(profile, before_warmup=True)
        tasks = plan(st, TASKS)
        assert _digest([list(t) for t in tasks]) == plan_sha, profile
        assert _digest(st.to_dict()) == settings_sha, profile
        assert "hr" not in st.to_dict()
        # Today's profile differs from that only by the warm-up it names (quick only).
        now = _settings(profile)
        assert {k: v for k, v in now.train.items() if k != "warmup"} == st.train
        assert now.train.get("warmup") == ("neutral" if profile == "quick" else None)
        assert list(count_by_stage(tasks)) == ["train", "bc", "fit", "evaluate", "cv"]  # study.json's counts


def test_each_sweep_training_is_regularised_towards_its_folds_bc() -> None:
    p = _hr_plan()
    sweep = {i: t for i, t in p.items() if i.startswith("train-VMC-hr")}
    assert sorted(sweep) == sorted(hr.train_id("VMC", lam, 0, f) for lam in FIVE[1:] for f in range(3))
    for lam in FIVE[1:]:
        for f in range(3):
            t = sweep[hr.train_id("VMC", lam, 0, f)]
            assert t.deps == (f"bc-s0-f{f}",)  # the BC of the fold's training pairs only
            assert t.settings["hr_bc"] == f"{T}/bc-s0-f{f}" and t.settings["hr_lambda"] == lam
            assert t.settings["variant"] == "VMC" and t.settings["seed"] == 0  # the first seed
            cfg = train_config(t.settings)
            assert (cfg.hr_lambda, cfg.hr_bc, cfg.variant) == (lam, f"{T}/bc-s0-f{f}", "VMC")
    assert not any("bc-s0" in t.deps or t.settings["hr_bc"] == f"{T}/bc-s0" for t in sweep.values())
    # lambda 0 trains nothing: it is the plain VMC's own run and fold fits
    assert not any("hr0-" in i for i in p)
    assert sum(t.kind == "train" for t in p.values()) == 2 * 8 + 4 * 3
    for f in range(3):
        cv = p[hr.cv_id(0, f)]
        m = cv.settings["models"]
        assert m["0"] == {"run": f"{T}/train-VMC-s0", "fit": f"{T}/fit-VMC-s0-f{f}/result.json"}
        assert m["BC"]["run"] == f"{T}/bc-s0-f{f}" and cv.settings["fold"] == f
        assert set(cv.deps) == {f"bc-s0-f{f}", f"fit-VMC-s0-f{f}",
                                *(hr.fit_id("VMC", lam, 0, f) for lam in FIVE[1:])}
        for lam in FIVE[1:]:  # fitted on the fold's training pairs, scored on its validation pairs
            fit = p[hr.fit_id("VMC", lam, 0, f)]
            assert fit.deps == (hr.train_id("VMC", lam, 0, f),) and fit.settings["fold"] == f
            assert m[hr.lam_key(lam)]["fit"] == f"{T}/{fit.id}/result.json"


def test_the_hr_models_train_their_base_variant_with_the_sweeps_pick() -> None:
    p = _hr_plan()
    pick = p[hr.SWEEP]
    assert set(pick.deps) == {*(hr.cv_id(0, f) for f in range(3)), "train-VMC-s0",
                              *(hr.train_id("VMC", lam, 0, f) for lam in FIVE[1:] for f in range(3))}
    for v in PAPER4:
        for seed in (0, 1):
            t = p[f"train-{v}_hr-s{seed}"]
            assert set(t.deps) == {hr.SWEEP, f"bc-s{seed}"}
            assert t.settings["variant"] == v and t.settings["hr_lambda"] == hr.CHOSEN  # static settings
            assert t.settings["hr_bc"] == f"{T}/bc-s{seed}"
            assert train_config(t.settings, 0.03).hr_lambda == 0.03  # what train_task builds from sweep.json
            with pytest.raises(ValueError, match="hr_lambda"):
                train_config(t.settings)
            fit = p[f"fit-{v}_hr-s{seed}-f1"]
            assert (fit.settings["variant"], fit.settings["model"]) == (v, f"{v}_hr")
            assert fit.deps == (f"train-{v}_hr-s{seed}",)
            assert f"{v}_hr" in p[f"cv-s{seed}-f1"].settings["models"]
            assert f"fit-{v}_hr-s{seed}" in p[f"evaluate-data-s{seed}"].deps
    plain = {t.id: t for t in plan(_settings("quick", PAPER4, evals=()), TASKS)}
    for i, t in plain.items():  # the plain models' trainings, BC and fits are untouched by the sweep
        if t.kind in ("train", "bc", "fit"):
            assert p[i] == t
    counts = count_by_stage(list(p.values()))
    assert counts == {"train": 28, "bc": 8, "fit": 76, "evaluate": 2, "cv": 9, hr.SWEEP: 1}


def test_with_another_sites_bc_one_sweep_training_per_lambda_serves_every_fold() -> None:
    other = {"path": "/elsewhere/BC", "sha256": "c" * 64}
    p = _hr_plan(other)
    sweep = [t for i, t in p.items() if i.startswith("train-VMC-hr")]
    assert sorted(t.id for t in sweep) == sorted(hr.train_id("VMC", lam, 0, None) for lam in FIVE[1:])
    assert all(t.deps == () and t.settings["hr_bc"] == "/elsewhere/BC" for t in sweep)
    assert p[hr.fit_id("VMC", 0.1, 0, 2)].deps == (hr.train_id("VMC", 0.1, 0, None),)
    mc = p["train-MC_hr-s1"]
    assert mc.deps == (hr.SWEEP,) and mc.settings["hr_bc"] == "/elsewhere/BC"


# --------------------------------------------------------------------------- the pick


def _scores(nll: dict[float, list[float]], bc: list[float], coll: float = 0.25) -> list[dict[str, Any]]:
    """cv_score_task documents, one per fold, with the sweep's model names."""
    n = len(bc)
    return [{"fold": f, "validation_nll": {"BC": bc[f], **{hr.lam_key(k): v[f] for k, v in nll.items()}},
             "collision_rate": {hr.lam_key(k): coll * (i + 1) for i, k in enumerate(nll)}, "test_pairs": []}
            for f in reversed(range(n))]  # in any order


def test_the_lowest_mean_validation_nll_over_the_folds_is_chosen() -> None:
    # 0.1 is best on no single fold but lowest on the mean (10.0): it wins
    nll = {0.0: [30.0, 30.0, 30.0], 0.01: [5.0, 40.0, 40.0], 0.1: [9.0, 11.0, 10.0], 0.3: [40.0, 5.0, 40.0]}
    doc = hr.sweep_curve("VMC", 0, list(nll), _scores(nll, [1.0, 1.0, 1.0]),
                         {"0": [0.97], "0.1": [0.9, 0.95, 1.0]})
    assert doc["chosen"] == 0.1 and doc["folds"] == [0, 1, 2]
    row = doc["rows"][2]
    assert row["lambda"] == 0.1 and row["validation_nll"] == [9.0, 11.0, 10.0]
    assert math.isclose(row["mean"], 10.0) and math.isclose(row["sd"], 1.0)
    assert math.isclose(row["final_success_mean"], 0.95) and row["collision_rate"] == 0.75
    assert doc["rows"][0]["final_success"] == [0.97] and doc["BC"]["mean"] == 1.0


def test_a_tie_goes_to_the_smaller_lambda_and_a_non_finite_score_never_wins() -> None:
    nll = {0.0: [20.0, 20.0], 0.03: [12.0, 8.0], 0.1: [10.0, 10.0], 0.3: [math.nan, 1.0]}
    doc = hr.sweep_curve("VMC", 0, [0.3, 0.1, 0.03, 0.0], _scores(nll, [2.0, 2.0]), {})
    assert doc["chosen"] == 0.03  # 0.03 and 0.1 both have mean 10: the smaller lambda
    assert doc["rows"][3]["mean"] is None  # 0.3 has a non-finite fold: no mean, never chosen
    assert hr.pick([{"lambda": 0.3, "mean": 5.0}, {"lambda": 0.01, "mean": 5.0}]) == 0.01


def test_where_a_large_lambda_turns_the_variant_into_bc() -> None:
    # lambda 0 is 100 nats from BC (101 vs 1); 0.1 closes 50 %, 0.3 closes 95 % (>= 90 %)
    nll = {0.0: [101.0, 101.0], 0.1: [51.0, 51.0], 0.3: [6.0, 6.0]}
    doc = hr.sweep_curve("VMC", 0, list(nll), _scores(nll, [1.0, 1.0]), {})
    assert [r["gap_to_bc_closed"] for r in doc["rows"]] == [0.0, 0.5, 0.95]
    assert doc["bc_like_from"] == 0.3 and doc["chosen"] == 0.3
    nll = {0.0: [101.0, 101.0], 0.1: [51.0, 51.0]}
    assert hr.sweep_curve("VMC", 0, list(nll), _scores(nll, [1.0, 1.0]), {})["bc_like_from"] is None


def test_the_sweep_task_writes_the_curve_and_the_pick(tmp_path: Path) -> None:
    from fitting.study.tasks import TASKS as FNS

    nll = {0.0: [3.0, 3.0], 0.1: [2.0, 2.5]}
    paths = []
    for d in _scores(nll, [1.0, 1.0]):
        p = tmp_path / f"cv{d['fold']}"
        atomic_write_json(p / "scores.json", d)
        paths.append(str(p))
    runs = {}
    for k, succ in (("0", [0.5]), ("0.1", [0.8, 1.0])):
        runs[k] = []
        for i, s in enumerate(succ):
            r = tmp_path / f"run{k}-{i}"
            r.mkdir()
            (r / "eval.csv").write_text(f"env_steps,success_rate\n100,0.0\n200,{s}\n")
            runs[k].append(str(r))
    work = tmp_path / "work"
    work.mkdir()
    settings = {"variant": "NC", "seed": 0, "lambdas": [0.0, 0.1], "scores": paths, "runs": runs}
    out = FNS[hr.SWEEP](work, settings)
    assert out == {"chosen": 0.1, "bc_like_from": None}
    doc = json.loads((work / hr.SWEEP_JSON).read_text())
    assert doc["chosen"] == 0.1 and doc["rows"][1]["final_success"] == [0.8, 1.0]


def test_the_report_shows_the_curve_the_pick_and_where_it_turns_into_bc() -> None:
    from fitting.study.report_md import hr_lines

    nll = {0.0: [101.0, 101.0], 0.1: [51.0, 51.0], 0.3: [6.0, 6.0]}
    doc = hr.sweep_curve("VMC", 0, list(nll), _scores(nll, [1.0, 1.0], coll=0.1), {"0.3": [0.5, 0.7]})
    h = {"lambdas": list(nll), "sweep_variant": "VMC", "bc": None, "sweep": doc, "chosen": doc["chosen"],
         "vs_plain": {"VMC_hr": {"base": "VMC", "NLL": [80.0, 40.0], "ADE": [2.0, 1.5], "FDE": [4.0, 3.0],
                                 "cv_mean": [101.0, 6.0]}}}
    md = "\n".join(hr_lines(h))
    assert "lambda* = 0.3" in md
    assert "| 0.3 **(chosen)** | 6.00 | 6.00 | 6.00 ± 0.00 | 0.95 | 0.30 | 0.50, 0.70 |" in md
    assert "| 0 | 101.00 | 101.00 | 101.00 ± 0.00 | 0.00 | 0.10 | n/a |" in md
    assert "within 10% of the lambda 0 model's distance to BC" in md and "**from lambda 0.3 on**" in md
    assert "| VMC_hr | VMC | 80.00 / 40.00 | 2.00 / 1.50 | 4.00 / 3.00 | 101.00 / 6.00 |" in md
    assert "did not finish" in "\n".join(hr_lines({**h, "sweep": None, "chosen": None}))


# --------------------------------------------------------------------------- settings


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return random_crossings(tmp_path_factory.mktemp("hr") / "main.csv", 6, 0)


def _st(data: Path, out: Path, *extra: str, profile: str = "quick") -> StudySettings:
    return settings_from_args(build_parser().parse_args(
        ["--data", str(data), "--profile", profile, "--out", str(out), *extra]))


def test_the_options_are_refused_by_name(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    hr4 = ["--variants", ",".join(PAPER4 + HR4)]
    for bad in ("0,-0.1", "0,abc", "0,nan", "0,inf", "0.1,0.3", "0", "0,0.1,0.1"):
        with pytest.raises(StudyError, match="--hr-lambdas"):
            _st(data, out, *hr4, "--hr-lambdas", bad)
    with pytest.raises(StudyError, match="unknown base variant 'XYZ'"):
        _st(data, out, "--variants", "VMC,XYZ_hr")
    for opt, val in (("--hr-lambdas", "0,0.1"), ("--hr-sweep-variant", "NC"), ("--hr-bc", str(tmp_path))):
        with pytest.raises(StudyError, match=f"{opt}: only with a _hr model"):
            _st(data, out, opt, val)  # the paper's four: nothing to regularise
    with pytest.raises(StudyError, match="--hr-sweep-variant VMC"):
        _st(data, out, "--variants", "NC,NC_hr")  # the default's plain run is not planned
    with pytest.raises(StudyError, match="--hr-bc .*not a BC folder"):
        _st(data, out, *hr4, "--hr-bc", str(tmp_path))
    st = _st(data, out, *hr4)
    assert st.hr == {"lambdas": FIVE, "sweep_variant": "VMC", "bc": None}  # the quick profile's five
    assert _st(data, out, "--variants", "NC,NC_hr", "--hr-sweep-variant", "NC", "--hr-lambdas", "0.1,0",
               profile="smoke").hr["lambdas"] == [0.0, 0.1]


def test_another_sites_bc_is_recorded_with_its_content_hash(data: Path, tmp_path: Path) -> None:
    bc = tmp_path / "BC"
    bc.mkdir()
    (bc / "bc.json").write_text(json.dumps({"format": "pedmujoco-bc", "state_file": "bc_state.pt"}))
    (bc / "bc_state.pt").write_bytes(b"weights")
    argv = ["--variants", "VMC,VMC_hr", "--hr-bc", str(bc)]
    out = tmp_path / "o"
    st = _st(data, out, *argv)
    assert st.hr["bc"]["path"] == str(bc.resolve()) and len(st.hr["bc"]["sha256"]) == 64
    atomic_write_json(out / "study.json", {"format": FORMAT, "settings": st.to_dict(), "tasks": {}})
    assert check_out(out, _st(data, out, *argv)) is not None  # the same folder: the same study
    (bc / "bc_state.pt").write_bytes(b"other weights")
    with pytest.raises(StudyError, match="hr:"):
        check_out(out, _st(data, out, *argv))


def test_a_study_folder_made_before_the_option_is_the_same_study(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    old = _st(data, out).to_dict()  # = what the code before wrote (the digests above)
    assert "hr" not in old
    atomic_write_json(out / "study.json", {"format": FORMAT, "settings": old, "tasks": {}})
    assert check_out(out, _st(data, out)) is not None
    with pytest.raises(StudyError, match="hr: None in .*variants:"):
        check_out(out, _st(data, out, "--variants", "NC,MC,VC,VMC,VMC_hr"))
    # a study.json published before the option: its settings, read back, are the same study
    from fitting.study.profiles import setting_differences

    pub = json.loads((Path(__file__).parents[1] / "docs/results/cqut/study.json").read_text())["settings"]
    assert "hr" not in pub
    back = StudySettings(**{**pub, "variants": tuple(pub["variants"]), "seeds": tuple(pub["seeds"]),
                            "eval_data": tuple(tuple(e) for e in pub["eval_data"])})
    assert setting_differences(pub, back.to_dict()) == []


def test_an_hr_training_reads_lambda_star_when_it_runs_and_records_it(data: Path, tmp_path: Path) -> None:
    """The smoke profile's BC and one regularised training run through the study's own task
    runner (no Ray): the training's settings say "chosen by hr-sweep"; its run's config.json
    says the lambda sweep.json holds, and the BC of its seed."""
    from fitting.study import store

    st = _st(data, tmp_path / "o", "--variants", "NC,NC_hr", "--hr-sweep-variant", "NC",
             "--hr-lambdas", "0,0.1", profile="smoke")
    tasks_dir = (tmp_path / "o" / "tasks").resolve()
    p = {t.id: t for t in plan(st, tasks_dir)}
    bc = p["bc-s0"]
    store.execute(str(tasks_dir), bc.id, bc.kind, bc.settings)
    atomic_write_json(tasks_dir / hr.SWEEP / hr.SWEEP_JSON, {"chosen": 0.1})  # as the pick writes it
    t = p["train-NC_hr-s0"]
    doc = store.execute(str(tasks_dir), t.id, t.kind, t.settings)
    assert doc["settings"]["hr_lambda"] == hr.CHOSEN and doc["result"]["hr_lambda"] == 0.1
    cfg = json.loads((tasks_dir / t.id / "config.json").read_text())["settings"]
    assert (cfg["variant"], cfg["hr_lambda"], cfg["hr_bc"]) == ("NC", 0.1, str(tasks_dir / "bc-s0"))
