"""TensorBoard by default: after a short run both agents' event files hold SB3's scalars and
the trainer's own; --no-tensorboard writes none."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import TINIER_TRAIN, tiny_settings
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from training.sac.launch import train
from training.settings.config import TrainConfig, parse

# Few parallel episodes so that some of them end (200 steps at most) within a short run;
# gradient steps only in the last 400 steps (they, not simulation, cost the time).
TINY = tiny_settings(TINIER_TRAIN, buffer_size=2_000, learning_starts=800, eval_every=600, log_every=200)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train(TrainConfig(**TINY, variant="VMC", steps=1200), tmp_path_factory.mktemp("tb") / "run")


def scalars(folder: Path) -> EventAccumulator:
    acc = EventAccumulator(str(folder))
    acc.Reload()
    return acc


def test_event_files_hold_sb3_and_trainer_scalars_for_both_agents(run: Path) -> None:
    for agent, own in (("pedestrian", "ped"), ("vehicle", "veh")):
        acc = scalars(run / "tensorboard" / agent)
        tags = set(acc.Tags()["scalars"])
        expected = {"train/actor_loss", "train/critic_loss", "train/ent_coef",  # SB3's own
                    "rollout/success_rate", "rollout/collision_rate", "rollout/ep_return",
                    "rollout/ped_return", "rollout/veh_return",
                    "eval/success_rate", "eval/collision_rate", "eval/goal_rate", "eval/ep_return"}
        assert expected <= tags, (agent, sorted(expected - tags))
        reward_tags = {t for t in tags if t.startswith("reward/")}
        assert reward_tags, f"{agent}: no reward terms in {sorted(tags)}"
        # Steps are joint environment steps: one row per log_every, the evaluations at eval_every.
        steps = [e.step for e in acc.Scalars("rollout/success_rate")]
        assert steps == [200, 400, 600, 800, 1000, 1200]
        assert [e.step for e in acc.Scalars("eval/success_rate")] == [600, 1200]
        # Rates are rates; the own return is the agent's column of progress.csv.
        assert all(0.0 <= e.value <= 1.0 for e in acc.Scalars("eval/success_rate"))
        ep = np.array([e.value for e in acc.Scalars("rollout/ep_return")])
        assert np.isfinite(ep).any(), f"{agent}: no training episode ended"
        col = np.array([e.value for e in acc.Scalars(f"rollout/{own}_return")])
        np.testing.assert_allclose(ep, col)
        other = "veh" if own == "ped" else "ped"
        theirs = np.array([e.value for e in acc.Scalars(f"rollout/{other}_return")])
        assert not np.allclose(ep, theirs, equal_nan=True)


def test_reward_terms_sum_to_the_episode_return(run: Path) -> None:
    # Every term of an episode is in reward/*, so the mean term sums add up to the mean return
    # of the same episodes (the window between two log rows).
    for agent, own in (("pedestrian", "ped"), ("vehicle", "veh")):
        acc = scalars(run / "tensorboard" / agent)
        terms = [t for t in acc.Tags()["scalars"] if t.startswith("reward/")]
        by_step: dict[int, float] = {}
        for t in terms:
            for e in acc.Scalars(t):
                by_step[e.step] = by_step.get(e.step, 0.0) + e.value
        ret = {e.step: e.value for e in acc.Scalars(f"rollout/{own}_return")}
        common = sorted(set(by_step) & set(ret))
        assert common, f"{agent}: no step with both reward terms and returns"
        for k in common:
            assert abs(by_step[k] - ret[k]) < 1e-3 * max(1.0, abs(ret[k])), (agent, k)


def test_no_tensorboard_writes_no_event_files(tmp_path: Path) -> None:
    cfg, _ = parse(["--no-tensorboard", "--steps", "160", "--n-envs", "8", "--net-arch", "8",
                    "--batch-size", "16", "--buffer-size", "2000", "--learning-starts", "64",
                    "--gradient-steps", "1", "--eval-every", "160", "--eval-episodes", "4",
                    "--log-every", "80"])
    assert cfg.tensorboard is False
    assert parse([])[0].tensorboard is True
    run = train(cfg, tmp_path / "run")
    assert not list(run.rglob("events.out.tfevents*"))
    assert (run / "progress.csv").is_file()


def test_missing_tensorboard_package_is_a_clear_error(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import training.sac.tb_log as T

    monkeypatch.setattr(T, "find_spec", lambda name: None)
    with pytest.raises(RuntimeError, match="--no-tensorboard"):
        T.TensorBoardLog(tmp_path, 4).attach({})
    T.TensorBoardLog(tmp_path, 4, enabled=False)  # off: no package needed
