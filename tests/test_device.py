"""--device cpu|cuda|auto: TrainConfig checks it, training.runfolder.agents resolves it for SB3's SAC.
The GPU test runs only where torch sees a CUDA device (none on the development machine)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pedmujoco.envs.env import PED
from pedmujoco.sim.batch import SimConfig
from training.runfolder.agents import agent_spaces, make_model, resolve_device
from training.settings.config import TrainConfig, parse

CUDA = torch.cuda.is_available()


def test_bad_device_is_refused_naming_the_setting() -> None:
    with pytest.raises(ValueError, match="setting device must be one of"):
        TrainConfig(device="gpu")


def test_default_is_cpu_and_the_paper_preset_asks_for_auto() -> None:
    assert TrainConfig().device == "cpu"
    cfg, _ = parse(["--preset", "paper"])
    assert cfg.device == "auto" and cfg.batch_size == 8192
    cfg, _ = parse(["--preset", "paper", "--device", "cpu"])
    assert cfg.device == "cpu"


def test_a_saved_config_without_device_ran_on_the_cpu() -> None:
    d = TrainConfig().to_dict()
    del d["device"]
    assert TrainConfig.from_dict(d).device == "cpu"


def test_auto_follows_what_torch_sees(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu"
    with pytest.raises(ValueError, match="no CUDA GPU"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda" and resolve_device("cpu") == "cpu"


def _model(device: str):  # type: ignore[no-untyped-def]
    cfg = TrainConfig(device=device, buffer_size=1000, batch_size=32)
    obs, act = agent_spaces(cfg, SimConfig())[PED]
    return make_model(cfg, obs, act, seed=0)


def test_cpu_model_trains_on_the_cpu() -> None:
    m = _model("cpu")
    assert m.device.type == "cpu"
    assert all(p.device.type == "cpu" for p in m.policy.parameters())


@pytest.mark.skipif(not CUDA, reason="no CUDA GPU: --device cuda not measured here")
def test_cuda_model_takes_a_gradient_step_on_the_gpu() -> None:
    m = _model("cuda")
    assert all(p.device.type == "cuda" for p in m.policy.parameters())
    obs_space, act_space = m.observation_space, m.action_space
    g = np.random.default_rng(0)
    for _ in range(64):
        m.replay_buffer.add(obs_space.sample()[None], obs_space.sample()[None], act_space.sample()[None],
                            np.array([g.normal()]), np.array([False]), [{}])
    before = [p.detach().clone() for p in m.actor.parameters()]
    m.train(gradient_steps=1, batch_size=32)
    assert any(not torch.equal(a, b) for a, b in zip(before, m.actor.parameters(), strict=True))
