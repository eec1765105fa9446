"""``python -m training.export``: exported actors give SB3's deterministic actions, load with
torch alone, carry a sidecar that describes their inputs and outputs, and never overwrite."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.task.variants import get_variant
from training.export import ExportError, export_run, main
from training.loader import load_run

FEATURES = {PED: pedestrian_features, VEH: vehicle_features}


@pytest.fixture(scope="module")
def exported(tiny_vmc_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return tiny_vmc_run, export_run(tiny_vmc_run, tmp_path_factory.mktemp("export") / "exported")


def _jit_load(path: Path) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch 2.13 deprecates TorchScript
        return torch.jit.load(str(path))


def test_exported_actions_equal_sb3_deterministic_actions(exported: tuple[Path, Path]) -> None:
    run, out = exported
    pol = load_run(run)
    v = get_variant("VMC")
    rng = np.random.default_rng(0)
    n = 256
    obs = {a: rng.uniform(0.0, 1.0, (n, len(FEATURES[a](v)))).astype(np.float32) for a in (PED, VEH)}
    want = dict(zip((PED, VEH), pol.act(obs[PED], obs[VEH], deterministic=True), strict=True))
    for agent in (PED, VEH):
        x = torch.from_numpy(obs[agent])
        ts = _jit_load(out / f"{agent}.pt")
        ep = torch.export.load(str(out / f"{agent}.pt2")).module()
        with torch.no_grad():
            got_ts = ts(x).numpy()
            got_ep = ep(x).numpy()
            # Physical features in, the env's normalisation inside: the same actions.
            raw = torch.from_numpy(Normaliser(FEATURES[agent](v)).denormalise(obs[agent]).astype(np.float32))
            got_raw = ts.forward_features(raw).numpy()
        for got in (got_ts, got_ep, got_raw):
            assert got.shape == want[agent].shape
            np.testing.assert_allclose(got, want[agent], atol=1e-5, rtol=0)
        # Physical actions, inside the env's Box, and not all at one bound (a real network).
        space = action_spaces(v, SimConfig())[agent]
        assert np.all(got_ts >= space.low - 1e-6) and np.all(got_ts <= space.high + 1e-6)
        assert np.ptp(got_ts[:, 0]) > 0


def test_sidecar_describes_inputs_outputs_variant_and_population(exported: tuple[Path, Path]) -> None:
    _, out = exported
    v = get_variant("VMC")
    ped = json.loads((out / "pedestrian.json").read_text())
    veh = json.loads((out / "vehicle.json").read_text())
    assert ped["variant"] == veh["variant"] == "VMC" and ped["variant_flags"]["acuity"] is True
    assert [f["name"] for f in ped["observation"]] == [f.name for f in pedestrian_features(v)]
    assert [(f["low"], f["high"], f["unit"]) for f in veh["observation"]] == \
        [(f.low, f.high, f.unit) for f in vehicle_features(v)]
    assert [(a["name"], a["unit"]) for a in ped["action"]] == \
        [("speed", "m/s"), ("heading_change", "rad"), ("gaze", "rad")]
    assert veh["action"] == [{"index": 0, "name": "target_accel", "unit": "m/s^2",
                              "meaning": veh["action"][0]["meaning"], "low": -5.0, "high": 3.0}]
    mid = Population.midpoint()
    assert ped["population"]["mu"] == dict(mid.mu) and ped["dt_s"] == pytest.approx(0.1)
    by_name = {f["name"]: f for f in ped["observation"]}
    assert by_name["nu_ped"]["kind"] == "parameter" and by_name["nu_ped"]["default"] == mid.mu["nu_ped"]
    assert by_name["sigma_nu_veh"]["default"] == mid.sigma["nu_veh"]
    assert by_name["veh_x_est"]["kind"] == "belief" and by_name["veh_x_est"]["default"] is None


def test_exported_actor_loads_with_torch_alone(exported: tuple[Path, Path]) -> None:
    """A fresh interpreter where this project, SB3 and Gymnasium cannot be imported."""
    _, out = exported
    code = f"""
import sys, json, warnings
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('pedmujoco', 'training', 'stable_baselines3', 'gymnasium'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
warnings.simplefilter('ignore')
import torch
meta = json.load(open({str(out / 'pedestrian.json')!r}))
m = torch.jit.load({str(out / 'pedestrian.pt')!r})
a = m(torch.full((1, len(meta['observation'])), 0.5))
lo = [x['low'] for x in meta['action']]; hi = [x['high'] for x in meta['action']]
assert all(l - 1e-6 <= v <= h + 1e-6 for v, l, h in zip(a[0].tolist(), lo, hi)), a
print('ok', a.shape[1])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=out)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok 3"


def test_out_must_be_new_or_empty_and_nothing_is_written(exported: tuple[Path, Path],
                                                          tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run, _ = exported
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("keep me")
    assert main([str(run), "--out", str(busy)]) == 2
    assert "not empty; nothing was written" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["notes.txt"]
    assert not list(tmp_path.glob(".tmp_*"))  # no temporary folder left behind
    # An empty folder is fine, and the CLI says what it wrote.
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(run), "--out", str(empty)]) == 0
    assert "pedestrian.pt" in capsys.readouterr().out
    assert sorted(p.name for p in empty.iterdir()) == sorted(
        f"{a}.{ext}" for a in (PED, VEH) for ext in ("json", "pt", "pt2"))
    with pytest.raises(ExportError, match="no such run folder"):
        export_run(tmp_path / "missing", tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_population_from_a_fit_result_goes_into_the_sidecar(exported: tuple[Path, Path],
                                                            tmp_path: Path) -> None:
    run, _ = exported
    fit = tmp_path / "result.json"
    fit.write_text(json.dumps({"best": {"mu_nu_ped": 0.03, "mu_w_veh": 4.0}}))
    assert main([str(run), "--out", str(tmp_path / "e"), "--population", str(fit)]) == 0
    side = json.loads((tmp_path / "e" / "vehicle.json").read_text())
    assert side["population"]["mu"]["nu_ped"] == 0.03 and side["population"]["mu"]["w_veh"] == 4.0
    assert {f["name"]: f["default"] for f in side["observation"]}["mu_nu_ped"] == 0.03
    assert "fit result" in side["population"]["source"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"best": {"mu_nu_cyclist": 1.0}}))
    assert main([str(run), "--out", str(tmp_path / "f"), "--population", str(bad)]) == 2
    assert not (tmp_path / "f").exists()
