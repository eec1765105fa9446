"""How the learners' rewards carry the time preference (issue 27; docs/training.md
"Time preference").

Why: SAC maximises a *discounted* return. With a terminal arrival reward of 40 and
gamma 0.99 per 0.1 s step, every step of delay loses about 1 % of it, an implicit time
cost of about 40 (1 - gamma) / dt = 4 per second: eight times the paper's named time
cost (0.5 /s) and far above the fitted ones, so the fitted coefficient cannot set the
pace. The objectives here change only the rewards the learners see (the env's rewards,
``infos`` and the logged returns are untouched), so one simulator serves all of them:

- ``discounted``: the env's rewards as they are (the paper and every run before issue 27).
- ``neutral_arrival``: the arrival term of the step with index k (0 = the episode's first
  step) is multiplied by gamma^(-k), so its discounted value at the episode's start is the
  arrival reward itself: the discount no longer charges for a late arrival. The dense
  terms (progress, effort, off-crossing) stay discounted.
- ``undiscounted``: every term of step k is multiplied by gamma^(-k). With the episode's
  time observed (the ``t`` feature), the soft Q-value at step k is then gamma^(-k) times
  the *undiscounted* return-to-go, so the greedy policy maximises the plain sum of the
  env's rewards over the episode: the named time cost ``c_time`` is the only time
  preference. The time limit is then part of the task (a finite horizon the agent sees),
  so truncation is terminal, not bootstrapped (Pardo et al. 2018, "Time limits in
  reinforcement learning": with the remaining time observed, a time-limit end is a true
  end). gamma still sets how far the critic's bootstrapping reaches, not what is optimal.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # training.settings.config imports this module: keep the simulator off its path
    from pedmujoco.sim.batch import StepInfo

TIME_PREFERENCES = ("discounted", "neutral_arrival", "undiscounted")
"""The values of ``TrainConfig.time_preference``."""


def check_time_preference(name: str) -> None:
    """A clear error naming the setting and the known values."""
    if name not in TIME_PREFERENCES:
        raise ValueError(f"setting time_preference (--time-preference) must be one of "
                         f"{', '.join(TIME_PREFERENCES)}, got {name!r}")


def step_index(steps_after: np.ndarray) -> np.ndarray:
    """Index k (0-based) of the step just taken, from the step counters after it."""
    return np.maximum(np.asarray(steps_after, dtype=np.int64) - 1, 0)


def learner_rewards(name: str, gamma: float, k: np.ndarray, reward: np.ndarray,
                    arrive: np.ndarray) -> np.ndarray:
    """The rewards a learner stores for one batched step.

    Args:
        name: a value of ``TIME_PREFERENCES``.
        gamma: the learner's discount per control step.
        k: (N,) index of the step in its episode (``step_index``).
        reward: (N,) the env's rewards of the step (the sum of the named terms).
        arrive: (N,) the step's ``arrive`` term (part of ``reward``).
    """
    if name == "discounted":
        return reward
    undo = np.power(gamma, -k.astype(float))  # gamma^(-k) >= 1
    if name == "neutral_arrival":
        return reward + arrive * (undo - 1.0)
    if name != "undiscounted":
        check_time_preference(name)  # raises: not a known name
    return reward * undo


def step_rewards(name: str, gamma: float, steps_after: np.ndarray, info: StepInfo
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(pedestrian, vehicle) learner rewards of one ``BatchSim.step`` (``steps_after``: its
    step counters after the step)."""
    k = step_index(steps_after)
    return (learner_rewards(name, gamma, k, info.ped_reward, info.ped_terms["arrive"]),
            learner_rewards(name, gamma, k, info.veh_reward, info.veh_terms["arrive"]))


def truncation_is_terminal(name: str) -> bool:
    """Whether an episode cut at the time limit ends the learner's return (no bootstrap)."""
    return name == "undiscounted"
