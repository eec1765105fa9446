"""Population fitting: BO finds a known minimum, a killed fit resumes to the identical
result, the same seeds give the same fit, known population means are recovered from
data simulated with them, and bad input is refused with a clear message."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import META, synthetic_pair, write_pairs

from data.canonical.load import Pair, make_set
from fitting.evaluation.rollout import full_segments, rollout
from fitting.fit import main
from fitting.optimise.bo import minimise
from fitting.optimise.bo_checkpoint import CheckpointMismatch
from fitting.optimise.bo_settings import BOSettings
from fitting.optimise.folds import fit_one
from fitting.optimise.setup import FitError, default_bounds, make_objective, parse_bound
from pedmujoco.humans.params import PARAM_RANGES, Population
from pedmujoco.task.observations import pedestrian_features, vehicle_features
from pedmujoco.task.variants import get_variant
from pedmujoco.world.geometry import SiteGeometry

DT = 0.1  # s


def bowl(centre: dict[str, float]):
    """A quadratic bowl with a known minimum (0 at ``centre``), counting its calls."""
    calls = []

    def f(p: dict[str, float]) -> float:
        calls.append(dict(p))
        return float(sum((p[k] - c) ** 2 for k, c in centre.items()))

    f.calls = calls  # type: ignore[attr-defined]
    return f


BOX = {"a": (-2.0, 2.0), "b": (-1.0, 3.0)}
CENTRE = {"a": 0.7, "b": 1.9}
SMALL = BOSettings(n_calls=24, n_initial=8, seed=3, n_points=500)


def test_bo_beats_its_random_start_on_a_known_bowl():
    res = minimise(bowl(CENTRE), BOX, SMALL, progress=False)
    best_random = min(e.nll for e in res.evaluations[: SMALL.n_initial])
    assert res.nll < best_random / 5  # the GP phase improved on random search 5-fold
    assert abs(res.best["a"] - 0.7) < 0.2 and abs(res.best["b"] - 1.9) < 0.2
    assert all(BOX[k][0] <= e.params[k] <= BOX[k][1] for e in res.evaluations for k in BOX)


def test_killed_fit_resumes_to_the_identical_result(tmp_path: Path):
    full = minimise(bowl(CENTRE), BOX, SMALL, progress=False)

    ck = tmp_path / "checkpoint.json"
    f = bowl(CENTRE)
    k = 13  # killed while evaluating point 14, after the GP phase had started

    def dies(p):
        if len(f.calls) == k:
            raise KeyboardInterrupt("killed")
        return f(p)

    with pytest.raises(KeyboardInterrupt):
        minimise(dies, BOX, SMALL, checkpoint=ck, progress=False)
    assert len(json.loads(ck.read_text())["evaluations"]) == k

    g = bowl(CENTRE)
    resumed = minimise(g, BOX, SMALL, checkpoint=ck, resume=True, progress=False)
    assert len(g.calls) == SMALL.n_calls - k  # nothing evaluated twice
    assert resumed.to_json() == full.to_json()  # bit-identical, every evaluation


def test_resume_refuses_a_checkpoint_of_another_fit(tmp_path: Path):
    ck = tmp_path / "checkpoint.json"
    minimise(bowl(CENTRE), BOX, BOSettings(n_calls=10, n_initial=5, seed=1), checkpoint=ck,
             progress=False)
    with pytest.raises(CheckpointMismatch, match="settings"):
        minimise(bowl(CENTRE), BOX, BOSettings(n_calls=10, n_initial=5, seed=2), checkpoint=ck,
                 resume=True, progress=False)


def test_same_seed_same_fit_other_seed_other_points():
    a = minimise(bowl(CENTRE), BOX, SMALL, progress=False).to_json()
    b = minimise(bowl(CENTRE), BOX, SMALL, progress=False).to_json()
    c = minimise(bowl(CENTRE), BOX, BOSettings(n_calls=24, n_initial=8, seed=4, n_points=500),
                 progress=False).to_json()
    assert a == b
    assert a["evaluations"][0] != c["evaluations"][0]


# --------------------------------------------------------------------------- pedestrian data


def _pair(pid: str, ped_x0: float, ped_y0: float, veh_x0: float, veh_v: float, n: int) -> Pair:
    """Pedestrian walking straight across at 1.2 m/s, vehicle at constant speed."""
    return synthetic_pair(pid, n, DT, veh_x0, veh_v, 0.0, ped_x0, ped_y0, 1.2, meta=META)


def _starts(n_pairs: int, n: int, seed: int = 0) -> list[Pair]:
    g = np.random.default_rng(seed)
    return [_pair(f"p{i}", g.uniform(-4, 4), g.uniform(-5, -2.5), g.uniform(15, 35),
                  g.uniform(6, 12), n) for i in range(n_pairs)]


class ParamReadingPolicy:
    """A cheap stand-in for a trained policy whose behaviour depends on the population,
    as a trained one's does through the parameters it observes: the pedestrian walks at
    0.7 + 2 w_ped m/s (its own w_ped, read from its observation), the driver targets a
    constant deceleration that the low-pass w_veh smooths. MC variant."""

    def __init__(self) -> None:
        self.variant = get_variant("MC")
        self.dt = DT
        f = pedestrian_features(self.variant)
        self._i = next(i for i, x in enumerate(f) if x.name == "w_ped")
        self._lo, self._hi = f[self._i].low, f[self._i].high
        assert any(x.name == "w_veh" for x in vehicle_features(self.variant))

    def act(self, obs_ped, obs_veh, deterministic=True):
        n = len(obs_ped)
        w_ped = self._lo + obs_ped[:, self._i].astype(float) * (self._hi - self._lo)
        ped = np.stack([0.7 + 2.0 * w_ped, np.zeros(n)], axis=1)  # m/s, rad
        return ped, np.full((n, 1), -3.0)  # m/s^2


def _simulated_real_data(policy, truth: Population, starts: list[Pair], seed: int):
    """The 'real' data: one rollout per start pair at the true population."""
    r = rollout(policy, policy.variant, truth, full_segments(starts), repeats=1, seed=seed)
    st = r.states
    pairs = []
    for i, p in enumerate(starts):
        n = len(p)
        pairs.append(Pair(p.pair_id, "simulated", DT, SiteGeometry(), p.t,
                          ped_x=st.ped_x[i, :n], ped_y=st.ped_y[i, :n], ped_speed=st.ped_speed[i, :n],
                          ped_heading=st.ped_heading[i, :n], veh_x=st.veh_x[i, :n],
                          veh_y=st.veh_y[i, :n], veh_speed=st.veh_speed[i, :n],
                          veh_heading=np.full(n, np.pi), meta=dict(META)))
    return make_set(pairs, "simulated", DT)


TRUTH = {"mu_w_ped": 0.12, "sigma_w_ped": 0.01, "mu_w_veh": 3.0, "sigma_w_veh": 0.3}


@pytest.mark.parametrize(("objective", "recovered"), [
    ("nll", ("mu_w_ped",)),  # the paper's NLL; it pulls mu_w_veh to its bound (docs/fitting.md)
    ("reverse", ("mu_w_ped", "mu_w_veh")),
])
def test_recovery_of_known_population_means(tmp_path: Path, objective: str, recovered: tuple):
    """Fit data simulated from a known population with the same policy (other rollout
    seeds): the fitted means are closer to the truth than the prior midpoint is, and
    within 20 % of the prior range of it (achieved: docs/fitting.md)."""
    policy = ParamReadingPolicy()
    truth = Population.from_flat(TRUTH)
    real = _simulated_real_data(policy, truth, _starts(24, 21), seed=123)
    obj = make_objective(policy, real, repeats=2, seed=7, segment_s=2.0, kind=objective)
    settings = BOSettings(n_calls=30, n_initial=12, seed=0, n_points=1000)
    res = fit_one(obj, "MC", default_bounds("MC"), settings, tmp_path, resume=False, context={},
                  progress=False, label="recovery")
    for key in recovered:
        (lo, hi) = PARAM_RANGES[key[3:]][0]
        true, fitted, mid = TRUTH[key], res.best[key], 0.5 * (lo + hi)
        assert abs(fitted - true) < abs(mid - true), (key, fitted, true)
        assert abs(fitted - true) < 0.20 * (hi - lo), (key, fitted, true)
    assert (tmp_path / "convergence.png").stat().st_size > 0


# --------------------------------------------------------------------------- command line


def _write(tmp_path: Path, pairs: list[Pair], name: str = "d.csv") -> Path:
    return write_pairs(tmp_path / name, pairs)


def test_cli_resume_after_kill_gives_the_uninterrupted_result(tmp_path: Path):
    data = _write(tmp_path, _starts(4, 21))
    args = ["--run", "constant:MC", "--data", str(data), "--iters", "10", "--initial", "4",
            "--repeats", "2", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "full")]) == 0
    assert main([*args, "--out", str(tmp_path / "killed")]) == 0
    # A kill after k iterations leaves a checkpoint of k evaluations (written atomically).
    ck = tmp_path / "killed" / "checkpoint.json"
    doc = json.loads(ck.read_text())
    doc["evaluations"] = doc["evaluations"][:6]
    ck.write_text(json.dumps(doc))
    (tmp_path / "killed" / "result.json").unlink()
    assert main([*args, "--out", str(tmp_path / "killed"), "--resume"]) == 0
    full = json.loads((tmp_path / "full" / "result.json").read_text())
    again = json.loads((tmp_path / "killed" / "result.json").read_text())
    assert again == full
    assert set(full["best"]) == {"mu_w_ped", "sigma_w_ped", "mu_w_veh", "sigma_w_veh"}


def test_nc_has_nothing_to_fit_and_is_scored_once(tmp_path: Path):
    data = _write(tmp_path, _starts(3, 21))
    assert main(["--run", "constant:NC", "--data", str(data), "--iters", "5", "--initial", "2",
                 "--repeats", "1", "--no-progress", "--out", str(tmp_path / "o")]) == 0
    res = json.loads((tmp_path / "o" / "result.json").read_text())
    assert res["best"] == {} and len(res["evaluations"]) == 1
    assert res["nll"] == res["evaluations"][0]["nll"]


def test_folds_score_each_fold_on_pairs_it_was_not_fitted_on(tmp_path: Path):
    data = _write(tmp_path, _starts(6, 21))
    assert main(["--run", "constant:NC", "--run", "constant:MC", "--data", str(data), "--folds", "3",
                 "--iters", "6", "--initial", "3", "--repeats", "1", "--no-progress",
                 "--out", str(tmp_path / "o")]) == 0
    s = json.loads((tmp_path / "o" / "folds.json").read_text())
    tests = [set(f["test_pairs"]) for f in s["folds"]]
    assert set().union(*tests) == {f"p{i}" for i in range(6)} and sum(map(len, tests)) == 6
    for f in s["folds"]:
        assert f["ranking"] == sorted(f["test"], key=f["test"].get)
    m = s["runs"]["constant_MC"]
    assert m["test_nll_mean"] == pytest.approx(np.mean(m["test_nll"]))


@pytest.mark.parametrize("bound", ["mu_w_veh=0.5:10", "sigma_nu_ped=-0.01:0.01", "mu_nu_veh=0.01:2"])
def test_bounds_outside_the_physical_range_are_refused(bound: str):
    with pytest.raises(FitError, match="physical range"):
        parse_bound(bound)


def test_cli_refuses_a_bad_bound_and_data_without_segments(tmp_path: Path, capsys):
    short = _write(tmp_path, _starts(3, 15), "short.csv")  # 1.4 s pairs: no 2 s segment
    assert main(["--run", "constant:MC", "--data", str(short), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "short.csv" in err and "no usable 2.0 s segment" in err
    ok = _write(tmp_path, _starts(3, 21))
    assert main(["--run", "constant:MC", "--data", str(ok), "--bound", "mu_w_veh=0:10",
                 "--out", str(tmp_path / "o")]) == 2
    assert "physical range" in capsys.readouterr().err
    assert main(["--run", "constant:VC", "--data", str(ok), "--bound", "mu_w_veh=1:5",
                 "--out", str(tmp_path / "o")]) == 2
    assert "has mu_w_veh" in capsys.readouterr().err
