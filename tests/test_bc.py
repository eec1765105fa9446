"""Behavioural cloning: the NC action inversion, recovery of a known policy, the policy
object, save/load and bad input (docs/bc.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from data.canonical.load import Pair, load_set, make_set, write_set
from fitting import bc_eval
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.world.start_states import EmbeddedStartSampler
from training.bc import pipeline as bc
from training.bc.samples import NC, PED_FEATURES, VEH_FEATURES, build_samples, validate_set

# A known linear policy of the raw NC features: action = bias + sum(coef * feature).
# Chosen so that over 4 s from the embedded start states every action stays inside
# the NC action Box and no vehicle stops (the generator asserts both), so the
# inversion is exact. The vehicle ignores its own acceleration (at k = 0 the data
# cannot tell the simulator's start value from the first action).
PED_SPEED = (1.3, {"veh_x_est": 0.02, "veh_speed_est": -0.04, "t": 0.05, "ped_y": -0.05})
PED_TURN = (0.0, {"ped_heading": -0.25, "ped_x": 0.005})
VEH_ACCEL = (0.6, {"veh_speed": -0.08, "ped_y_est": 0.08, "veh_x": 0.01, "ped_vy_est": 0.05})


def linear(feat: np.ndarray, names: tuple[str, ...], spec: tuple[float, dict[str, float]]) -> np.ndarray:
    bias, coef = spec
    return bias + sum(c * feat[:, names.index(n)] for n, c in coef.items())


class LinearPolicy:
    """The generating policy, as a JointPolicy on normalised NC observations."""

    variant = NC
    dt = 0.1

    def __init__(self) -> None:
        self.pn, self.vn = Normaliser(pedestrian_features(NC)), Normaliser(vehicle_features(NC))

    def act(self, obs_ped, obs_veh, deterministic=True):
        fp, fv = self.pn.denormalise(obs_ped), self.vn.denormalise(obs_veh)
        ped = np.stack([linear(fp, PED_FEATURES, PED_SPEED), linear(fp, PED_FEATURES, PED_TURN)], 1)
        return ped, linear(fv, VEH_FEATURES, VEH_ACCEL)[:, None]


def synthetic_set(n_pairs: int = 24, n_steps: int = 40, seed: int = 1):
    """Run the NC simulator with LinearPolicy and record the true states as canonical
    pairs, cut at the first sample where either agent is done (after that the
    simulator ignores that agent's actions, so they could not be inverted)."""
    cfg = SimConfig()
    rng = np.random.default_rng(seed)
    sampler = EmbeddedStartSampler(cfg.geometry)
    sim = BatchSim(n_pairs, NC, cfg)
    for i in range(n_pairs):
        sim.reset_one(i, draw_episode(rng, sampler, cfg.max_steps, population=Population.midpoint()))
    pol = LinearPolicy()
    cols = {c: [] for c in ("ped_x", "ped_y", "ped_speed", "ped_heading", "veh_x", "veh_speed")}
    alive = np.ones(n_pairs, bool)
    length = np.zeros(n_pairs, int)
    lo, hi = np.array([0.0, -cfg.ped_turn_max]), np.array([cfg.ped_speed_max, cfg.ped_turn_max])
    for _ in range(n_steps + 1):
        for c in cols:
            agent = sim.ped if c.startswith("ped_") else sim.veh  # "ped_x" is sim.ped.x
            cols[c].append((sim.gait.speed if c == "ped_speed" else getattr(agent, c[4:])).copy())
        length += alive
        ap, av = pol.act(*sim.observe())
        assert np.all((ap[alive] > lo) & (ap[alive] < hi)), "generator left the pedestrian Box"
        assert np.all((av[alive] > cfg.veh_accel_min) & (av[alive] < cfg.veh_accel_max))
        assert np.all(sim.veh.speed[alive] + av[alive, 0] * cfg.dt > 0.1), "a vehicle would stop"
        sim.step(ap, av)
        alive &= ~(sim.ped.done | sim.veh.done | sim.ended)
    arr = {c: np.array(v).T for c, v in cols.items()}
    pairs = []
    for i in range(n_pairs):
        n = int(length[i])
        if n < 5:
            continue
        pairs.append(Pair(
            f"syn{i:02d}", "synthetic", cfg.dt, cfg.geometry, np.round(np.arange(n) * cfg.dt, 9),
            veh_y=np.zeros(n), veh_heading=np.full(n, math.pi),
            meta={"clip": "syn", "ped_track_id": i, "veh_track_id": i, "time_offset_s": 0.0,
                  "n_others_within_10m": 0},
            **{c: arr[c][i, :n] for c in cols},
        ))
    return make_set(pairs, "synthetic", cfg.dt, cfg.geometry)


@pytest.fixture(scope="module")
def syn_path(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("bc") / "syn.csv"
    write_set(synthetic_set(), p)
    return p


@pytest.fixture(scope="module")
def syn(syn_path):
    return load_set(syn_path)


@pytest.fixture(scope="module")
def trained(syn):
    cfg = bc.BCConfig(ped_epochs=800, veh_epochs=800)
    return bc.fit_bc(syn, cfg)


def test_inverted_actions_are_the_generating_policy(syn):
    """Features at k and the inverted NC actions k -> k+1 of simulator data are exactly
    the generating policy's inputs and outputs (to the file's 1e-6 rounding)."""
    smp = build_samples(syn)
    assert len(syn) >= 10 and len(smp.ped_x) > 300
    np.testing.assert_allclose(smp.ped_y[:, 0], linear(smp.ped_x, PED_FEATURES, PED_SPEED), atol=1e-4)
    np.testing.assert_allclose(smp.ped_y[:, 1], linear(smp.ped_x, PED_FEATURES, PED_TURN), atol=1e-4)
    np.testing.assert_allclose(smp.veh_y[:, 0], linear(smp.veh_x, VEH_FEATURES, VEH_ACCEL), atol=1e-3)
    assert all(f == 0.0 for f in smp.clipped_fraction.values())


def test_replaying_inverted_actions_reproduces_the_trajectories(syn):
    """Closed loop with the inverted actions retraces the data: the inversion is exact."""
    policy = LinearPolicy()
    report = bc_eval.evaluate(syn, _as_bc_like(policy))
    assert report["closed_loop_replay"]["ped_ade_m"] < 1e-4
    assert report["closed_loop_replay"]["veh_ade_m"] < 1e-4
    assert report["one_step_position_replay"]["ped_pos_err_m"] < 1e-5


def _as_bc_like(pol: LinearPolicy):
    """Give the linear policy the raw-feature entry point the evaluator also uses."""

    class Wrapped(LinearPolicy):
        def act_raw(self, fp, fv):
            ped = np.stack([linear(fp, PED_FEATURES, PED_SPEED), linear(fp, PED_FEATURES, PED_TURN)], 1)
            return ped, linear(fv, VEH_FEATURES, VEH_ACCEL)[:, None]

    return Wrapped()


def test_bc_recovers_linear_policy(syn, trained):
    """One-step MSE close to zero: R^2 > 0.99 on every action, and the closed loop
    stays within a few centimetres of the data (the policy, not just the labels, is learnt)."""
    policy, _, _ = trained
    r = bc_eval.evaluate(syn, policy)
    a = r["one_step_actions"]
    for name in ("ped_speed_cmd", "ped_turn", "veh_accel_cmd"):
        assert a[f"{name}_r2"] > 0.99, (name, a)
    assert a["ped_speed_cmd_mse"] < 1e-3  # (m/s)^2
    assert a["veh_accel_cmd_mse"] < 1e-3  # (m/s^2)^2
    assert r["closed_loop"]["ped_ade_m"] < 0.05
    assert r["closed_loop"]["veh_ade_m"] < 0.1


def test_policy_is_a_deterministic_joint_policy_in_the_action_box(trained):
    policy, _, _ = trained
    assert isinstance(policy, JointPolicy) and policy.variant.name == "NC" and policy.dt == 0.1
    obs = np.random.default_rng(0).uniform(0, 1, (200, len(PED_FEATURES)))
    obv = np.random.default_rng(1).uniform(0, 1, (200, len(VEH_FEATURES)))
    ap, av = policy.act(obs, obv, deterministic=False)
    ap2, av2 = policy.act(obs, obv)
    np.testing.assert_array_equal(ap, ap2)
    np.testing.assert_array_equal(av, av2)
    cfg = SimConfig()
    assert np.all((ap[:, 0] >= 0) & (ap[:, 0] <= cfg.ped_speed_max))
    assert np.all(np.abs(ap[:, 1]) <= cfg.ped_turn_max + 1e-12)
    assert np.all((av >= cfg.veh_accel_min) & (av <= cfg.veh_accel_max))


def test_cli_writes_a_folder_that_loads_to_the_same_policy(syn_path, tmp_path):
    out = tmp_path / "bc_run"
    rc = bc.main(["--data", str(syn_path), "--out", str(out), "--ped-epochs", "30",
                  "--veh-epochs", "40", "--early-stop-fold", "0"])
    assert rc == 0
    assert not (out / "report.json").exists()  # training writes no evaluation
    assert bc_eval.main(["--data", str(syn_path), "--bc", str(out)]) == 0
    meta = json.loads((out / "bc.json").read_text())
    assert meta["format"] == bc.FORMAT and meta["variant"] == "NC" and meta["dt"] == 0.1
    assert meta["features"]["vehicle"] == list(VEH_FEATURES)
    assert bc.is_bc_dir(out) and (out / "loss_curves.png").stat().st_size > 0
    # Held-out fold: the kept weights are those of the lowest held-out loss.
    for agent in ("pedestrian", "vehicle"):
        t = meta["training"][agent]
        assert t["best_val_loss"] is not None and 1 <= t["kept_epoch"] <= t["epochs_run"]
    assert set(meta["split"]["held_out"]).isdisjoint(meta["split"]["train"])
    report = json.loads((out / "report.json").read_text())
    loaded = bc.load_bc(out)
    syn = load_set(syn_path)
    again = bc_eval.evaluate(syn, loaded)
    assert again["one_step_actions"] == pytest.approx(report["all_pairs"]["one_step_actions"], rel=1e-6)
    assert again["closed_loop"] == pytest.approx(report["all_pairs"]["closed_loop"], rel=1e-6)
    # The evaluator takes the folder and, rolling the same deterministic policy out,
    # finds the same closed-loop ADE as this report (mean of the two agents).
    from fitting.evaluate import main as evaluate_main

    assert evaluate_main(["--data", str(syn_path), "--model", f"BC={out}", "--out", str(tmp_path / "ev"),
                          "--repeats", "1", "--no-figures"]) == 0
    table = json.loads((tmp_path / "ev" / "table.json").read_text())
    c = report["all_pairs"]["closed_loop"]
    assert table["models"]["BC"]["ADE"] == pytest.approx(0.5 * (c["ped_ade_m"] + c["veh_ade_m"]), rel=1e-6)


def test_fewer_than_two_pairs_is_a_clear_error(syn, tmp_path):
    one = make_set(syn.pairs[:1], "synthetic", syn.dt, syn.site)
    with pytest.raises(ValueError, match="at least 2"):
        bc.fit_bc(one, bc.BCConfig(ped_epochs=1, veh_epochs=1))
    path = tmp_path / "one.csv"
    write_set(one, path)
    assert bc.main(["--data", str(path), "--out", str(tmp_path / "o")]) == 2
    assert not bc.is_bc_dir(tmp_path / "o")


def test_inconsistent_dt_is_a_clear_error(syn):
    p = syn.pairs[1]
    odd = Pair(p.pair_id, p.source, 0.2, p.site, p.t * 2, p.ped_x, p.ped_y, p.ped_speed, p.ped_heading,
               p.veh_x, p.veh_y, p.veh_speed, p.veh_heading, dict(p.meta))
    mixed = make_set([syn.pairs[0], odd], "synthetic", syn.dt, syn.site)
    with pytest.raises(ValueError, match=rf"pair {p.pair_id!r} has dt 0.2"):
        validate_set(mixed)
    gap = Pair(p.pair_id, p.source, p.dt, p.site, np.r_[p.t[:3], p.t[3:] + 0.05], p.ped_x, p.ped_y,
               p.ped_speed, p.ped_heading, p.veh_x, p.veh_y, p.veh_speed, p.veh_heading, dict(p.meta))
    with pytest.raises(ValueError, match="inconsistent dt"):
        bc.fit_bc(make_set([syn.pairs[0], gap], "synthetic", syn.dt, syn.site), bc.BCConfig())
