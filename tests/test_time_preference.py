"""The learners' time preference (training.settings.time_preference) and the analytic pace optimum
(training.settings.optimal_pace): what each objective makes the discounted return of an episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import tiny_settings

from pedmujoco.task.rewards import RewardConfig
from training.runfolder.site import training_site
from training.sac.trainer import Trainer
from training.settings.config import PRESETS, TrainConfig
from training.settings.optimal_pace import (
    driver_comfort_stake,
    driver_optimum,
    driver_rewards,
    learner_return,
    pedestrian_optimum,
    pedestrian_rewards,
    pedestrian_time_stake,
)
from training.settings.time_preference import learner_rewards, step_index

R = RewardConfig()
WIDTH = 6.1  # m, DUT's median start to goal


def test_discounted_stores_the_env_rewards_unchanged() -> None:
    rew = np.array([0.1, -0.3, 39.2])
    out = learner_rewards("discounted", 0.99, np.arange(3), rew, np.array([0.0, 0.0, 39.2]))
    assert out is rew  # the paper's objective: the very same array, bit for bit


@pytest.mark.parametrize("gamma", [0.9, 0.99, 0.995])
def test_undiscounted_makes_the_discounted_learner_return_the_plain_sum(gamma: float) -> None:
    """sum_k gamma^k r'_k = sum_k r_k for a 6 s crossing: the discount charges nothing."""
    rew, arrive = pedestrian_rewards(1.4, 0.275, WIDTH, R)
    assert learner_return(rew, arrive, gamma, "undiscounted") == pytest.approx(rew.sum(), rel=1e-12)
    assert learner_return(rew, arrive, gamma, "discounted") < rew.sum() - 1.0  # it does without


def test_neutral_arrival_keeps_the_arrival_worth_its_reward_at_any_time() -> None:
    """Arriving at step 40 or at step 150 is worth 40 - 0.5 t at the episode's start."""
    for k in (40, 150):
        arrive = np.zeros(k + 1)
        arrive[k] = R.arrive_base - R.arrive_time_cost * (k + 1) * 0.1
        got = learner_return(arrive, arrive, 0.99, "neutral_arrival")
        assert got == pytest.approx(arrive[k], rel=1e-12)
        assert learner_return(arrive, arrive, 0.99, "discounted") < 0.7 * arrive[k]


def test_step_index_counts_from_zero() -> None:
    assert step_index(np.array([1, 2, 60])).tolist() == [0, 1, 59]


def test_undiscounted_optimal_walking_speed_falls_with_the_effort_weight() -> None:
    """Without the discount the effort weight sets the pace: about 1.9, 1.45 and 1.05 m/s over
    the paper's range; gamma 0.99 hurries every one of them (its implicit time cost)."""
    fast = [pedestrian_optimum(w, WIDTH, 0.99, "discounted").best for w in (0.05, 0.275, 0.5)]
    slow = [pedestrian_optimum(w, WIDTH, 0.99, "undiscounted").best for w in (0.05, 0.275, 0.5)]
    assert slow[0] > slow[1] > slow[2]
    assert 1.3 <= slow[1] <= 1.6 and slow[2] <= 1.2
    assert all(f > s for f, s in zip(fast, slow, strict=True))


def test_undiscounted_optimum_follows_the_named_time_cost() -> None:
    """A larger c_time (1/s) makes a faster walk optimal; at c_time 0 effort alone sets it, at
    the slowest speed of the grid (U(v, v) grows with v, progress pays the same at any pace)."""
    w = 0.275
    v = [pedestrian_optimum(w, WIDTH, 0.99, "undiscounted", c_time=c).best for c in (0.0, 0.25, 2.0)]
    assert v[0] == 0.5 and v[0] < v[1] < v[2]


def test_driver_comfort_cost_makes_a_gentle_acceleration_optimal() -> None:
    """From 1.5 m/s over 25 m: without comfort cost the hardest acceleration (3 m/s^2) is best;
    with 0.44 /((m/s^2)^2 s), undiscounted, 1 m/s^2 or less."""
    assert driver_optimum(1.5, 25.0, 9.0, 0.99, "undiscounted").best == 3.0
    assert driver_optimum(1.5, 25.0, 9.0, 0.99, "undiscounted", c_comfort=0.44).best <= 1.0
    rew, arrive = driver_rewards(1.5, 25.0, 0.0, 1.5, R)
    assert rew.sum() == pytest.approx(R.arrive_base - R.arrive_time_cost * len(rew) * 0.1)
    assert len(rew) * 0.1 == pytest.approx(25.0 / 1.5, abs=0.1)  # 16.7 s at constant speed


def test_the_paper_preset_keeps_the_discounted_return_and_old_runs_load_as_it() -> None:
    assert PRESETS["paper"]["time_preference"] == "discounted"
    d = TrainConfig().to_dict()
    del d["time_preference"]  # a config.json written before issue 27
    assert TrainConfig.from_dict(d).time_preference == "discounted"
    with pytest.raises(ValueError, match="time_preference.*undiscounted"):
        TrainConfig(time_preference="average")


TINY = tiny_settings(n_envs=4, buffer_size=2_000, learning_starts=10_000, eval_every=10_000, eval_episodes=4,
                     log_every=10_000, learner_processes=1, tensorboard=False,
                     extent='{"time_limit": 1.0}')  # 10-step episodes: most are cut by the time limit


@pytest.mark.parametrize("pref", ["discounted", "undiscounted"])
def test_trainer_stores_the_objectives_rewards_and_ends(tmp_path: Path, pref: str) -> None:
    """The replay buffers hold the env's rewards times gamma^(-k) ('undiscounted'), and an
    episode cut at its time limit is terminal only there (a finite horizon it observes)."""
    cfg = TrainConfig(**TINY, time_preference=pref, gamma=0.9)
    tr = Trainer(cfg, tmp_path / "run", training_site(cfg), progress=False)
    env_r: list[np.ndarray] = []
    ks: list[np.ndarray] = []
    cut: list[np.ndarray] = []
    step = tr.sim.step

    def spy(a_ped: np.ndarray, a_veh: np.ndarray):  # type: ignore[no-untyped-def]
        live = ~tr.sim.ended & ~tr.sim.ped.done
        info = step(a_ped, a_veh)
        env_r.append(info.ped_reward[live])
        ks.append(tr.sim.steps[live] - 1)
        cut.append(info.truncated[live])
        return info

    tr.sim.step = spy  # type: ignore[method-assign]
    for _ in range(30):
        tr.step()
    buf = tr.models["pedestrian"].replay_buffer
    n = buf.pos
    stored = buf.rewards[:n, 0]
    undo = 0.9 ** -np.concatenate(ks).astype(float) if pref == "undiscounted" else 1.0
    want = np.concatenate(env_r) * undo
    np.testing.assert_allclose(stored, want.astype(np.float32), rtol=1e-6)
    truncated = np.concatenate(cut)
    assert truncated.any()
    assert bool(buf.dones[:n, 0][truncated].all()) == (pref == "undiscounted")


def test_a_parameter_that_moves_no_optimum_is_worth_nothing_to_follow() -> None:
    """Undiscounted at w_ped 0.275 on a 3.5 m crossing the best speed is 1.45 m/s for every
    c_time of 0.5-1 /s: a walker blind to c_time loses nothing there, and something once
    the range reaches the slow optima of small time costs."""
    high = tuple(np.linspace(0.5, 1.0, 5))
    assert {pedestrian_optimum(0.275, 3.5, 1.0, "undiscounted", c_time=c).best for c in high} == {1.45}
    flat = pedestrian_time_stake(0.275, 3.5, 1.0, "undiscounted", high)
    assert flat.blind_pace == 1.45 and flat.regret == pytest.approx(0.0, abs=1e-9)
    assert flat.span > 0  # the optimum's value still falls with the cost: value is not behaviour
    full = pedestrian_time_stake(0.275, 3.5, 1.0, "undiscounted", tuple(np.linspace(0.0, 1.0, 5)))
    assert full.regret > 0.1 and full.blind_pace < 1.45


def test_the_blind_drivers_regret_is_the_comfort_it_pays_or_the_time_it_loses() -> None:
    """Without a comfort cost the best acceleration is the action limit (3 m/s^2); over
    c_comfort 0-0.5 a blind driver's best fixed acceleration lies between, and its regret is
    no more than either extreme's."""
    none = driver_comfort_stake(1.5, 23.75, 13.0, 1.0, "undiscounted", (0.0,))
    assert none.blind_pace == 3.0 and none.regret == 0.0
    cc = tuple(np.linspace(0.0, 0.5, 5))
    st = driver_comfort_stake(1.5, 23.75, 13.0, 1.0, "undiscounted", cc)
    assert 0.0 < st.blind_pace < 3.0 and st.regret > 0

    def regret(a: float) -> float:
        return max(driver_optimum(1.5, 23.75, 13.0, 1.0, "undiscounted", c_comfort=c).value
                   - learner_return(*driver_rewards(1.5, 23.75, a, 13.0, R, c_comfort=c), 1.0, "undiscounted")
                   for c in cc)
    assert st.regret == pytest.approx(regret(st.blind_pace)) and st.regret <= min(regret(0.25), regret(3.0))
