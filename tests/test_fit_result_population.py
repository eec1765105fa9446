"""One reader of fit results (``Population.from_fit_result``) for evaluation, export and the demo:
what it reads back equals what was fitted, and every bad file is refused naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fitting.evaluation.models import EvaluationError, load_population
from pedmujoco.humans.params import Population
from training.export import ExportError, read_population


def test_fitted_values_come_back_and_the_rest_stays_the_midpoint(tmp_path: Path) -> None:
    p = tmp_path / "result.json"
    p.write_text(json.dumps({"best": {"mu_w_veh": 7.5, "sigma_nu_ped": 0.004}, "nll": 3.0}))
    pop = Population.from_fit_result(p)
    mid = Population.midpoint()
    assert pop.mu["w_veh"] == 7.5 and pop.sigma["nu_ped"] == 0.004
    assert pop.mu["nu_ped"] == mid.mu["nu_ped"]  # not fitted: the midpoint, as from_flat gives
    assert load_population(p) == pop == read_population(p)


@pytest.mark.parametrize("text, why", [
    ("{not json", "cannot read"),
    ('{"nll": 2.0}', "no 'best' mapping"),
    ('[1, 2]', "no 'best' mapping"),
    ('{"best": {"mu_speed": 1.0}}', "unknown population parameter"),
])
def test_bad_fit_results_are_refused_naming_the_file(tmp_path: Path, text: str, why: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(text)
    for call, err in ((Population.from_fit_result, ValueError), (load_population, EvaluationError),
                      (read_population, ExportError)):
        with pytest.raises(err, match=why) as e:
            call(p)
        assert str(p) in str(e.value)


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="missing.json: cannot read fit result"):
        Population.from_fit_result(tmp_path / "missing.json")
