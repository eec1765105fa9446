"""The human regulariser's parts (issue 32): the KL, the buffer and hook, BC on the true state, the settings.

What could be wrong and is checked here: the closed-form KL not being the KL of the two
tanh-squashed distributions SAC and pi_BC are; the term pulling the wrong way or not
reaching the actor through SB3's ``train()``; BC's targets not in SB3's action units, or
infinite at a Box's edge; BC's inputs not being the true state's NC features; the logged KL
depending on where a learner lives; bad settings or an unusable BC folder accepted. The
trained runs are tests/test_human_regulariser_runs.py.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import tiny_config
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

from pedmujoco.envs.env import PED
from pedmujoco.sim.config import SimConfig
from training.runfolder.agents import agent_spaces, make_model
from training.runfolder.hr_loss import BC_INFO, BCTargetBuffer, bc_pre_tanh_mean, gaussian_kl
from training.sac.hr_targets import BC_DIMS, BCTargets, true_nc_features
from training.sac.launch import start_run, train
from training.settings.config import TrainConfig, parse

BC = Path(__file__).resolve().parents[1] / "models" / "cqut" / "BC"  # a published BC folder


# --- the KL -----------------------------------------------------------------------------------

def test_gaussian_kl_is_zero_at_equality_positive_otherwise_and_pulls_the_mean_to_bc() -> None:
    mean = torch.tensor([[0.3, -1.0]], requires_grad=True)
    log_std = torch.log(torch.tensor([[0.2, 0.2]]))
    bc = torch.tensor([[0.3, -1.0]])
    assert float(gaussian_kl(mean, log_std, bc, float(np.log(0.2))).detach()) == pytest.approx(0.0, abs=1e-7)
    assert float(gaussian_kl(mean, log_std, bc, float(np.log(0.5))).detach()) > 0.0  # other sd
    far = torch.tensor([[1.0, -2.0]])
    kl = gaussian_kl(mean, log_std, far, float(np.log(0.2)))
    # Closed form of the two dimensions: (dm)^2 / (2 s^2) with equal sds.
    assert float(kl.detach()) == pytest.approx((0.7**2 + 1.0**2) / (2 * 0.2**2), rel=1e-5)
    kl.backward()
    assert mean.grad is not None
    step = -mean.grad[0]  # gradient descent's direction: towards BC's mean in each dimension
    assert float(step[0]) > 0 and float(step[1]) < 0


def test_the_closed_form_is_the_kl_of_the_two_tanh_squashed_policies() -> None:
    """The KL SAC's squashed Gaussian has to pi_BC, estimated by sampling actions in [-1, 1]
    and SB3's own log-densities (tanh correction included), equals the pre-tanh closed form."""
    torch.manual_seed(0)
    n = 400_000
    mean, log_std = torch.tensor([[0.4, -1.5]]), torch.log(torch.tensor([[0.5, 0.3]]))
    bc_mean, bc_sd = torch.tensor([[-0.2, -2.0]]), 0.2
    pi = SquashedDiagGaussianDistribution(2).proba_distribution(mean.expand(n, 2), log_std.expand(n, 2))
    bc = SquashedDiagGaussianDistribution(2).proba_distribution(bc_mean.expand(n, 2),
                                                                torch.full((n, 2), float(np.log(bc_sd))))
    u = pi.distribution.rsample()  # pre-tanh samples: the log-densities need no atanh of edge actions
    a = torch.tanh(u)
    per_sample = pi.log_prob(a, u) - bc.log_prob(a, u)
    estimate, se = float(per_sample.mean()), float(per_sample.std()) / np.sqrt(n)
    closed = float(gaussian_kl(mean, log_std, bc_mean, float(np.log(bc_sd))))
    assert closed == pytest.approx(estimate, abs=4 * se + 1e-3)
    assert closed > 1.0  # far enough apart that a wrong form (e.g. no variance terms) would show


def _buffer_model(hr_lambda: float, seed: int = 0) -> tuple[Any, np.ndarray]:
    """A pedestrian SAC whose buffer holds random transitions with zero rewards and, at
    every state, the same BC target."""
    cfg = tiny_config(variant="NC", hr_lambda=hr_lambda, hr_bc=str(BC) if hr_lambda else "",
                      batch_size=64, learning_rate=3e-3)
    obs_space, act_space = agent_spaces(cfg, SimConfig())[PED]
    model = make_model(cfg, obs_space, act_space, seed=seed, bc_dims=BC_DIMS[PED] if hr_lambda else 0)
    g = np.random.default_rng(seed)
    target = np.array([1.2, -0.8])  # pi_BC's pre-tanh mean, the same at every state
    for _ in range(500):
        o, o2 = g.uniform(0, 1, obs_space.shape), g.uniform(0, 1, obs_space.shape)
        a = g.uniform(-1, 1, act_space.shape)
        info = {BC_INFO: target} if hr_lambda else {}
        model.replay_buffer.add(o, o2, a, np.array([0.0]), np.array([False]), [info])
    return model, target


def _mean_gap(model: Any, target: np.ndarray) -> float:
    """Mean |actor's pre-tanh mean - BC's| on 200 held states no transition was made in."""
    obs = torch.as_tensor(np.random.default_rng(9).uniform(0, 1, (200, model.observation_space.shape[0])),
                          dtype=torch.float32)
    with torch.no_grad():
        mean, _, _ = model.actor.get_action_dist_params(obs)
    return float(np.abs(mean[:, :2].numpy() - target).mean())


def test_through_sb3s_train_a_large_lambda_moves_the_actor_mean_to_bc_and_lambda_zero_does_not() -> None:
    gaps = {}
    for lam in (0.0, 10.0):
        model, target = _buffer_model(lam)
        before = _mean_gap(model, target)
        model.train(gradient_steps=150, batch_size=64)
        gaps[lam] = (before, _mean_gap(model, target))
        if lam:
            assert isinstance(model.replay_buffer, BCTargetBuffer)
            assert model.logger.name_to_value["train/hr_kl"] > 0  # logged as SB3 logs its losses
    (b0, a0), (b1, a1) = gaps[0.0], gaps[10.0]
    assert b0 == pytest.approx(b1)  # the same initial actor
    assert a1 < 0.25 * b1  # pulled to BC's mean
    assert a0 > 0.5 * b0  # SAC alone, on zero rewards, has no reason to go there


def test_the_logged_kl_is_the_kl_of_the_last_train_calls_steps() -> None:
    """Not a running mean since the model was built (a learner in a child process, whose logger
    is never dumped, would then log another value than one in the trainer's process)."""
    model, _ = _buffer_model(1.0)
    model.train(gradient_steps=3, batch_size=64)
    actor_before = {k: v.clone() for k, v in model.actor.state_dict().items()}
    model.train(gradient_steps=1, batch_size=64)
    logged = model.logger.name_to_value["train/hr_kl"]
    obs, bc_mean = model.replay_buffer.last_batch  # the second call's one batch
    model.actor.load_state_dict(actor_before)  # the actor that step's KL was taken of
    with torch.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
        kl = float(gaussian_kl(mean[:, :2], log_std[:, :2], bc_mean, float(np.log(0.2))).mean())
    assert logged == pytest.approx(kl, rel=1e-5)


def test_bc_targets_are_the_atanh_of_bc_actions_in_sb3_units_kept_finite_at_the_box_edges() -> None:
    m = bc_pre_tanh_mean(np.array([-1.0, 0.0, 0.5, 1.0]))
    assert np.all(np.isfinite(m)) and m[1] == 0.0 and m[2] == pytest.approx(np.arctanh(0.5))
    assert m[0] == -m[3] and m[3] == pytest.approx(np.arctanh(0.99))


# --- BC on the true state -------------------------------------------------------------------------

def test_bc_inputs_are_the_true_states_nc_features(tmp_path: Path) -> None:
    """In NC perception is perfect, so the true-state features must be NC's own observation."""
    tr = start_run(tiny_config(variant="NC", steps=200), tmp_path / "nc")
    for _ in range(30):
        tr.step()
    ped, veh = true_nc_features(tr.sim)
    o_ped, o_veh = tr.sim.observe()
    np.testing.assert_allclose(tr.sim.ped_norm(ped), o_ped, atol=1e-9)
    np.testing.assert_allclose(tr.sim.veh_norm(veh), o_veh, atol=1e-9)


def test_in_vmc_bc_reads_the_true_state_not_the_agents_belief(tmp_path: Path) -> None:
    """VMC's driver perceives the pedestrian through noise: BC's ped_x_est must be the true x."""
    tr = start_run(tiny_config(variant="VMC", steps=200), tmp_path / "vmc")
    for _ in range(30):
        tr.step()
    _, veh = true_nc_features(tr.sim)
    raw = tr.sim.raw_features()
    np.testing.assert_array_equal(veh["ped_x_est"], raw["ped_x"])
    assert np.abs(raw["ped_x_est"] - raw["ped_x"]).max() > 1e-3  # the belief is not the truth


def test_loading_bc_leaves_the_acting_stream_alone() -> None:
    """BC's nets are built before their weights load, which draws from torch's global
    generator: the stream the trainer's stochastic actions come from."""
    cfg = tiny_config(variant="VMC", hr_lambda=1.0, hr_bc=str(BC))
    torch.manual_seed(7)
    before = torch.get_rng_state()
    BCTargets(str(BC), SimConfig(), agent_spaces(cfg, SimConfig()))
    assert torch.equal(torch.get_rng_state(), before)


# --- settings and bad input ---------------------------------------------------------------------------

def test_the_options_are_on_the_command_line() -> None:
    cfg, _ = parse(["--hr-lambda", "0.5", "--hr-bc", str(BC), "--hr-bc-sd", "0.3"])
    assert (cfg.hr_lambda, cfg.hr_bc, cfg.hr_bc_sd) == (0.5, str(BC), 0.3)
    assert parse([])[0].hr_lambda == 0.0  # off by default


@pytest.mark.parametrize(("changes", "says"), [
    ({"hr_lambda": -0.1, "hr_bc": str(BC)}, "--hr-lambda"),
    ({"hr_lambda": float("nan"), "hr_bc": str(BC)}, "--hr-lambda"),
    ({"hr_lambda": 0.1}, "--hr-bc"),
    ({"hr_lambda": 0.1, "hr_bc": str(BC), "hr_bc_sd": 0.0}, "--hr-bc-sd"),
])
def test_bad_settings_are_refused_naming_the_option(changes: dict[str, Any], says: str) -> None:
    with pytest.raises(ValueError, match=says):
        TrainConfig(**changes)


def _broken_bc(tmp_path: Path, how: str) -> Path:
    d = tmp_path / f"bc-{how}"
    shutil.copytree(BC, d)
    meta = json.loads((d / "bc.json").read_text())
    if how == "variant":
        meta["variant"] = "VMC"
    elif how == "dt":
        meta["dt"] = 0.2
    elif how == "agents":  # the nets swapped: the pedestrian's takes the vehicle's 9 features
        sd = torch.load(d / "bc_state.pt", weights_only=True)
        torch.save({"pedestrian": sd["vehicle"], "vehicle": sd["pedestrian"]}, d / "bc_state.pt")
    (d / "bc.json").write_text(json.dumps(meta))
    return d


@pytest.mark.parametrize(("how", "says"), [("variant", "variant"), ("dt", "dt 0.2"),
                                           ("agents", "size mismatch"), ("missing", "no bc.json")])
def test_a_bc_folder_that_does_not_fit_is_refused_naming_the_option_and_folder(
        tmp_path: Path, how: str, says: str) -> None:
    folder = tmp_path / "nothing" if how == "missing" else _broken_bc(tmp_path, how)
    cfg = tiny_config(variant="VMC", steps=100, hr_lambda=0.1, hr_bc=str(folder))
    with pytest.raises(ValueError, match=f"(?s)--hr-bc {re.escape(str(folder))}.*{says}"):
        train(cfg, tmp_path / "run")
