"""Training runs of both SAC agents: smoke runs, resume, Ctrl-C, the loader, bad input.

Tiny settings (a few hundred steps, small nets and buffers) keep every test in seconds;
speed and learning quality are measured by bench/train_speed.py, not here.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY_TRAIN, pair_meta, synthetic_pair, tiny_config, write_pairs

from pedmujoco.envs.env import PED, VEH, action_spaces
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import PAPER_VARIANTS, get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler
from training.loader import load_run
from training.runfolder.run_dir import RunError
from training.sac.launch import resume_run, start_run, train
from training.sac.run import main
from training.sac.trainer import Trainer
from training.settings.config import TrainConfig, parse

TINY = TINY_TRAIN


def tiny(**kw) -> TrainConfig:  # type: ignore[no-untyped-def]
    return tiny_config(**kw)


def fresh_observations(variant: str, n: int = 32, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    sim = BatchSim(n, get_variant(variant))
    rng = np.random.default_rng(seed)
    sampler = EmbeddedStartSampler()
    for i in range(n):
        sim.reset_one(i, draw_episode(rng, sampler, sim.cfg.max_steps))
    return sim.observe()


@pytest.mark.parametrize("variant", PAPER_VARIANTS)
def test_smoke_run_writes_a_loadable_run(tmp_path: Path, variant: str) -> None:
    out = train(tiny(variant=variant, steps=240), tmp_path / "run")
    for name in ("config.json", "pedestrian.zip", "vehicle.zip", "progress.csv", "eval.csv",
                 "reward_curve.png", "checkpoint/state.pkl"):
        assert (out / name).exists(), name
    meta = json.loads((out / "config.json").read_text())
    assert meta["variant"] == variant and meta["settings"]["seed"] == 0
    assert meta["versions"]["stable_baselines3"] != "not installed"
    pol = load_run(out, variant=variant)
    assert pol.variant.name == variant and pol.dt == pytest.approx(0.1)
    o_ped, o_veh = fresh_observations(variant)
    space = action_spaces(get_variant(variant), SimConfig())
    torch.manual_seed(0)
    for det in (True, False):
        a_ped, a_veh = pol.act(o_ped, o_veh, deterministic=det)
        assert a_ped.shape == (32, space[PED].shape[0]) and a_veh.shape == (32, 1)
        for a, sp in ((a_ped, space[PED]), (a_veh, space[VEH])):
            assert np.all(a >= sp.low - 1e-6) and np.all(a <= sp.high + 1e-6)
    # Deterministic actions repeat; stochastic ones vary between calls.
    assert np.array_equal(pol.act(o_ped, o_veh, True)[0], pol.act(o_ped, o_veh, True)[0])
    assert not np.array_equal(pol.act(o_ped, o_veh, False)[0], pol.act(o_ped, o_veh, False)[0])


def test_goal_and_collision_transitions_stop_bootstrapping(tmp_path: Path) -> None:
    """An arrival (+40 - 0.5 t >= 30) or a collision (-40) ends that agent's episode, so its
    transition is terminal; ordinary steps (|r| < 5, and the driver's -30 non-yield penalty)
    never are, and truncations keep bootstrapping. The discounted objective, whose stored
    rewards are the env's (the undiscounted one scales them and ends at the time limit:
    tests/test_time_preference.py)."""
    tr = start_run(tiny(variant="VMC", steps=800, learning_starts=10_000, time_preference="discounted"),
                   tmp_path / "run")
    tr.run()
    seen_terminal = 0
    for agent in (PED, VEH):
        buf = tr.models[agent].replay_buffer
        n = buf.size()
        assert 0 < n <= tr.env_steps
        r, d = buf.rewards[:n, 0], buf.dones[:n, 0]
        assert np.all(d[(r >= 20.0) | (r <= -39.9)] == 1.0)
        assert np.all(d[np.abs(r) < 5.0] == 0.0)
        seen_terminal += int(d.sum())
        assert np.all(np.abs(buf.actions[:n]) <= 1.0 + 1e-6)  # SB3's scaled action space
    assert seen_terminal > 0


def _summary(tr: Trainer) -> dict:
    return {
        "env_steps": tr.env_steps, "episodes": tr.episodes, "grad_steps": tr.grad_steps(),
        "buffers": [tr.models[a].replay_buffer.size() for a in (PED, VEH)],
        "buffer_pos": [tr.models[a].replay_buffer.pos for a in (PED, VEH)],
        "progress": [r["env_steps"] for r in tr.progress_rows],
    }


def test_resume_matches_an_uninterrupted_run(tmp_path: Path) -> None:
    n = 320
    full = start_run(tiny(steps=2 * n), tmp_path / "full")
    full.run()
    half = start_run(tiny(steps=n), tmp_path / "half")
    half.run()
    assert half.env_steps == n
    resumed = resume_run(tmp_path / "half", {"steps": 2 * n})
    assert resumed.env_steps == n  # starts from the checkpoint, not from zero
    resumed.run()
    assert _summary(resumed) == _summary(full)
    # The exact loop state is restored, so the learned weights agree too.
    for a in (PED, VEH):
        p1 = full.models[a].policy.state_dict()
        p2 = resumed.models[a].policy.state_dict()
        assert all(torch.equal(p1[k], p2[k]) for k in p1)
    cfg = json.loads((tmp_path / "half" / "config.json").read_text())
    assert cfg["settings"]["steps"] == 2 * n and cfg["resumed"][0]["from_step"] == n


def test_ctrl_c_writes_a_checkpoint_that_resumes(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    tr = start_run(tiny(steps=400), tmp_path / "run")
    real_step, calls = tr.step, {"n": 0}

    def step_then_interrupt() -> None:
        calls["n"] += 1
        real_step()
        if calls["n"] == 20:  # Ctrl-C in the middle of the iteration: deferred to its end
            tr._request_stop(signal.SIGINT, None)

    monkeypatch.setattr(tr, "step", step_then_interrupt)
    assert tr.run() == "interrupted"
    again = resume_run(tmp_path / "run")
    assert again.env_steps == 20 * 8
    assert again.models[PED].replay_buffer.size() == tr.models[PED].replay_buffer.size()
    again.run()
    assert again.env_steps == 400


def test_load_run_refuses_another_variant(tmp_path: Path) -> None:
    out = train(tiny(variant="NC", steps=96), tmp_path / "run")
    with pytest.raises(RunError, match="trained for variant NC, not VMC"):
        load_run(out, variant="VMC")
    with pytest.raises(RunError, match="not a run folder"):
        load_run(tmp_path)


def test_unknown_variant_is_a_clear_error(capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--variant", "XYZ", "--out", "/nonexistent/never"]) == 2
    assert "unknown variant 'XYZ'" in capsys.readouterr().err
    assert not Path("/nonexistent/never").exists()


def test_out_holding_another_run_is_refused_and_untouched(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = train(tiny(variant="NC", steps=96), tmp_path / "run")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main(["--variant", "VMC", "--steps", "96", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already holds a run (variant NC" in err and "nothing was overwritten" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_resume_refuses_changed_learning_settings(tmp_path: Path) -> None:
    train(tiny(steps=96), tmp_path / "run")
    with pytest.raises(RunError, match="setting batch_size is 32 in the run"):
        resume_run(tmp_path / "run", {"batch_size": 64})


def test_invalid_data_file_is_a_clear_error(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.csv"
    bad.write_text("pair_id,t,ped_x\np1,0.0,1.0\n")
    (tmp_path / "bad.meta.json").write_text("{not json")
    out = tmp_path / "out"
    assert main(["--data", str(bad), "--steps", "96", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--data" in err and "bad.meta.json" in err
    assert not out.exists()
    assert main(["--data", str(tmp_path / "missing.csv"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err


def test_paper_preset_and_cli_settings() -> None:
    cfg, _ = parse(["--preset", "paper", "--seed", "3", "--steps", "1000"])
    assert cfg.net_arch == (256, 128, 64) and cfg.batch_size == 8192
    assert cfg.gradient_steps == 4  # the preset's schedule did not move with the default's
    assert cfg.tau == 0.005 < TrainConfig().tau  # nor its tau (RLlib's default, the paper's library)
    assert cfg.learning_rate == 1e-3 and cfg.gamma == 0.995
    assert cfg.seed == 3 and cfg.steps == 1000
    with pytest.raises(ValueError, match="steps must be > 0"):
        TrainConfig(steps=0)


def _write_data_set(path: Path, site) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    pairs = []
    for k in range(12):
        v = rng.uniform(5.0, 10.0)
        x0, px, py = rng.uniform(12.0, 25.0), rng.uniform(-4.0, 4.0), rng.uniform(-5.0, -3.0)
        pairs.append(synthetic_pair(f"p{k}", 21, 0.1, x0, v, 0.0, px, py, 1.3, site,
                                    meta=pair_meta("c0", k, 100 + k)))
    write_pairs(path, pairs, site=site)


def test_data_set_gives_its_site_and_start_states(tmp_path: Path) -> None:
    """With --data the scene takes the data set's site (here a 6 m lane) and training
    episodes start where the data's episodes start (vehicle 12-25 m out, below 10 m/s)."""
    from pedmujoco.world.geometry import SiteGeometry

    site = SiteGeometry(lane_width=6.0, crossing_width=4.0, kerb_near_y=-3.0, kerb_far_y=3.0)
    path = tmp_path / "set.csv"
    _write_data_set(path, site)
    tr = start_run(tiny(steps=96, data=str(path)), tmp_path / "run")
    assert tr.sim.cfg.geometry == site
    pol_site = json.loads((tmp_path / "run" / "config.json").read_text())["sim"]["geometry"]
    assert pol_site["lane_width"] == 6.0
    starts = [d.start for d in tr._eval_draws]
    assert all(8.0 <= s.veh_x <= 30.0 for s in starts)
    assert np.mean([s.veh_speed for s in starts]) < 10.5
    tr.run()
    assert load_run(tmp_path / "run").geometry == site


def test_rerun_option_records_evaluation_rollouts(tmp_path: Path) -> None:
    tr = start_run(tiny(steps=96, rerun_every=48, rerun_rollouts=1), tmp_path / "run")
    tr.run()
    rrds = sorted((tmp_path / "run" / "rerun").glob("step_*.rrd"))
    assert [p.name for p in rrds] == ["step_000000048.rrd", "step_000000096.rrd"]
    assert all(p.stat().st_size > 1000 for p in rrds)
