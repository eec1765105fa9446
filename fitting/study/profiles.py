"""Profiles of ``python -m fitting.study`` and the study's resolved settings.

A profile fixes every knob of the study (seeds, folds, BO budget, repeats, training
length and network, BC epochs); command-line options override single knobs. The
resolved :class:`StudySettings` is what ``DIR/study.json`` stores and what a re-run is
compared with, so a changed setting is refused by name (docs/study.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

QUICK_TIME_PREFERENCE = "undiscounted"
"""The quick profile's objective (training.settings.time_preference; docs/training.md "Time preference")."""

#: Training settings per profile: ``training.settings.config.TrainConfig`` fields over a preset.
#: ``max_minutes`` stays 0: a wall-clock stop would make a run depend on the load.
_TRAIN: dict[str, dict[str, Any]] = {
    # The paper's hyper-parameter table (training.settings.config.PRESETS["paper"]) at the project's
    # default length (600k joint steps; the paper's "20,000 RLlib iterations" has no
    # env-step count).
    "paper": {"preset": "paper", "steps": 600_000},
    # The fast preset ([64, 64]), each run trained until an evaluation reaches 95 % success
    # (issue 27: the studies before compared policies at a fixed 150k steps, some of them
    # unconverged), 300k steps at most (a run stopped by the cap is marked in the report).
    # The target critics' rate 0.005 and four gradient steps of 256 per training call, not
    # the fast preset's 0.02 and two of 512: on CQUT-PVI's start states VMC reached 95 % in
    # 150k steps with them, and with tau 0.02 its driver learnt to yield and stay (vehicle
    # goal rate 0-0.37 at 300k-400k; 0.905 at 250k with tau 0.005 and two of 512;
    # docs/training.md "On CQUT-PVI's start states"). Schedule, rate and objective are
    # spelled out so that a study folder made with others (the discounted return and 150k
    # steps before issue 27; two of 512 and tau 0.02 in the DUT study of 2026-12-18) is
    # refused by name, not mixed.
    # The warm-up drawn about a physical 0 (training.sac.warmup): from CQUT's start states
    # the whole Box's braking bias left NC's driver standing at 300k steps; the neutral one
    # reached 95 % in 50k (docs/training.md "Warm-up actions").
    "quick": {"preset": "fast", "steps": 300_000, "stop_success": 0.95, "eval_episodes": 100,
              "checkpoint_every": 25_000, "batch_size": 256, "gradient_steps": 4, "tau": 0.005,
              "time_preference": QUICK_TIME_PREFERENCE, "warmup": "neutral"},
    # Seconds: tiny nets, a few hundred steps, a checkpoint half-way so restarts resume.
    "smoke": {"preset": "fast", "steps": 600, "n_envs": 8, "net_arch": [16, 16], "batch_size": 32,
              "buffer_size": 2_000, "learning_starts": 200, "gradient_steps": 1, "eval_every": 600,
              "eval_episodes": 4, "log_every": 100, "checkpoint_every": 300},
}

#: The human regulariser's weights swept on the validation folds (issue 32; docs/study.md
#: "Human regulariser"), per profile, when ``_hr`` variants are asked for (none otherwise).
HR_LAMBDAS: dict[str, tuple[float, ...]] = {"paper": (0.0, 0.01, 0.03, 0.1, 0.3),
                                           "quick": (0.0, 0.01, 0.03, 0.1, 0.3),
                                           "smoke": (0.0, 0.1)}
HR_SWEEP_VARIANT = "VMC"
"""The variant the weight is swept on (``--hr-sweep-variant``)."""

PROFILES: dict[str, dict[str, Any]] = {
    "paper": {"seeds": (0, 1, 2), "folds": 3, "iters": 500, "initial": 100, "repeats": 5,
              "eval_repeats": 5, "bc_ped_epochs": 200, "bc_veh_epochs": 15_000},
    "quick": {"seeds": (0, 1), "folds": 3, "iters": 100, "initial": 30, "repeats": 2,
              "eval_repeats": 5, "bc_ped_epochs": 200, "bc_veh_epochs": 15_000},
    "smoke": {"seeds": (0,), "folds": 2, "iters": 4, "initial": 2, "repeats": 1,
              "eval_repeats": 1, "bc_ped_epochs": 10, "bc_veh_epochs": 30},
}


@dataclass(frozen=True)
class StudySettings:
    """Everything that defines the study's results (wall-clock knobs excluded)."""

    data: str
    """Absolute path of the canonical CSV the models are trained and fitted on."""
    data_sha256: str
    """Its content hash: a changed file under the same name is a changed setting."""
    profile: str
    variants: tuple[str, ...]
    seeds: tuple[int, ...]
    folds: int
    iters: int
    initial: int
    repeats: int
    """Rollouts per 2 s segment in the fits (paper: 5)."""
    eval_repeats: int
    """Rollouts per pair in the full-length evaluation (paper: 5)."""
    bc_ped_epochs: int
    bc_veh_epochs: int
    train: dict[str, Any]
    """TrainConfig overrides (with "preset") of every training run."""
    eval_data: tuple[tuple[str, str, str], ...] = ()
    """(name, absolute path, sha256) of each ``--eval-data`` set."""
    segment_s: float = 2.0
    fold_seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    hr: dict[str, Any] = field(default_factory=dict)
    """The human regulariser's sweep, only with ``_hr`` variants (else empty, and absent from
    :meth:`to_dict`, so a study folder made before the option is the same study):
    ``lambdas`` (ascending, 0 first), ``sweep_variant``, ``bc`` (None: each seed's own BC
    task; else ``{"path", "sha256"}`` of the ``--hr-bc`` folder)."""

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if not self.hr:
            d.pop("hr")
        d["variants"] = list(self.variants)
        d["seeds"] = list(self.seeds)
        d["eval_data"] = [list(e) for e in self.eval_data]
        return d


def profile_defaults(profile: str) -> dict[str, Any]:
    """The knobs of ``profile`` (a copy), ``train`` included."""
    if profile not in PROFILES:
        raise ValueError(f"--profile {profile!r}: known profiles are {', '.join(PROFILES)}")
    d = dict(PROFILES[profile])
    d["train"] = dict(_TRAIN[profile])
    return d


def setting_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Names of the settings whose values differ (JSON-normalised), sorted."""
    import json

    norm = lambda v: json.loads(json.dumps(v))  # noqa: E731 - tuples -> lists
    keys = set(old) | set(new)
    return sorted(k for k in keys if norm(old.get(k)) != norm(new.get(k)))
