"""The settings runs were trained with before a setting existed (``LEGACY``: a run saved
without it resumes as it ran), the defaults of issue 16's time, and the named presets.

Why apart from :mod:`training.settings.config`: these are records of what was (and what the
paper's table asks), not the settings' definitions and checks; ``config`` imports them, and
``from training.settings.config import LEGACY, PRESETS`` keeps working.
"""

from __future__ import annotations

from typing import Any

LEGACY: dict[str, Any] = {"learner_processes": 1, "learner_rng": "shared", "adam": "loop",
                          "time_preference": "discounted", "warmup": "box"}
"""How runs saved without these settings trained (so they resume as they ran); also the
defaults before issue 16 with ``BEFORE_ISSUE_16``'s schedule."""
BEFORE_ISSUE_16: dict[str, Any] = {**LEGACY, "batch_size": 256, "gradient_steps": 4, "tau": 0.005}
"""The defaults when issue 16 was filed (``bench/train_speed.py compare``): ``LEGACY``, four
gradient steps of 256 per call and the tau of then (both always saved in config.json)."""

PRESETS: dict[str, dict[str, Any]] = {
    # Paper, Table "Hyperparameters for the RL algorithm".
    "paper": {"net_arch": (256, 128, 64), "learning_rate": 1e-3, "gamma": 0.995, "batch_size": 8192,
              "gradient_steps": 4, "device": "auto",  # 4: the schedule it had before issue 16
              "tau": 0.005,  # not in the paper's table: RLlib's SAC default, which the paper used
              "time_preference": "discounted",  # the paper's discounted return
              "warmup": "box"},  # RLlib's random warm-up: uniform over the action space
    "fast": {},
}
