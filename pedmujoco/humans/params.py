"""Non-policy parameters (paper, "Non-policy parameters of human constraints").

Two-stage sampling: a population (mu, sigma) per parameter, then one individual
value per episode from N(mu, sigma), kept in its physical range. Fitting and
evaluation fix the population; training draws it from the paper's ranges.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PARAM_NAMES = ("nu_ped", "nu_veh", "w_ped", "w_veh")
"""The paper's four; training draws them first, in this order (seeding contract)."""
EXTRA_PARAM_NAMES = ("c_time_ped", "c_time_veh", "c_comfort_veh")
"""Opt-in parameters the paper's Discussion proposes to fit (docs/environment.md "Opt-in
parameters"): each agent's time-cost coefficient (reward per second of simulation time at
arrival) and the driver's comfort cost on acceleration. Only variants with
``time_cost`` / ``veh_comfort`` use them; they are drawn after every other random number of
an episode, so the paper's variants see exactly the draws they saw before."""
ALL_PARAM_NAMES = PARAM_NAMES + EXTRA_PARAM_NAMES

# Paper ranges: ((mu_low, mu_high), (sigma_low, sigma_high)).
PARAM_RANGES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "nu_ped": ((0.01, 0.1), (0.001, 0.01)),  # rad
    "nu_veh": ((0.01, 0.1), (0.001, 0.01)),  # rad
    "w_ped": ((0.05, 0.5), (0.005, 0.05)),  # dimensionless effort weight
    "w_veh": ((1.0, 10.0), (0.1, 1.0)),  # dimensionless low-pass constant
    # Opt-in (not the paper's): ranges centred on the paper's fixed values where it has one.
    "c_time_ped": ((0.0, 1.0), (0.0, 0.1)),  # 1/s: reward lost per second before arrival (paper 0.5)
    "c_time_veh": ((0.0, 1.0), (0.0, 0.1)),  # 1/s (paper 0.5)
    "c_comfort_veh": ((0.0, 0.5), (0.0, 0.05)),  # 1/((m/s^2)^2 s): cost of a^2 per second (paper 0)
}

# Individual values are kept at or above these floors ("kept positive"); w_veh >= 1
# because a low-pass constant below 1 would overshoot its target.
PARAM_FLOORS = {"nu_ped": 1e-4, "nu_veh": 1e-4, "w_ped": 1e-4, "w_veh": 1.0,
                "c_time_ped": 0.0, "c_time_veh": 0.0, "c_comfort_veh": 0.0}
EXTRA_DEFAULTS = {"c_time_ped": 0.5, "c_time_veh": 0.5, "c_comfort_veh": 0.0}
"""The paper's fixed values of the opt-in parameters (RewardConfig.arrive_time_cost; no comfort
term): a Population built without them holds these with sigma 0."""


def population_keys(params: tuple[str, ...] = ALL_PARAM_NAMES) -> list[str]:
    """Flat names used by fitting: mu_nu_ped, sigma_nu_ped, ..."""
    return [f"{s}_{p}" for p in params for s in ("mu", "sigma")]


@dataclass(frozen=True)
class Population:
    """Population (mu, sigma) of each non-policy parameter: the paper's four (required) and
    the opt-in ones (missing ones take ``EXTRA_DEFAULTS`` with sigma 0)."""

    mu: Mapping[str, float] = field(default_factory=dict)
    sigma: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if any(p not in self.mu or p not in self.sigma for p in EXTRA_PARAM_NAMES):
            object.__setattr__(self, "mu", {**EXTRA_DEFAULTS, **self.mu})
            object.__setattr__(self, "sigma", {**{p: 0.0 for p in EXTRA_PARAM_NAMES}, **self.sigma})
        for p in ALL_PARAM_NAMES:
            if p not in self.mu or p not in self.sigma:
                raise ValueError(f"Population needs mu and sigma for {p}")
            if not (self.sigma[p] >= 0) or not np.isfinite(self.mu[p]):
                raise ValueError(f"Population {p}: need finite mu and sigma >= 0")

    @classmethod
    def midpoint(cls) -> Population:
        """The centre of the ranges: the default when nothing is fitted. The opt-in parameters
        too (c_time 0.5, the paper's value; c_comfort_veh 0.25), so an opt-in variant is
        evaluated unfitted at the centre of what it was trained on."""
        return cls(
            mu={p: float(np.mean(PARAM_RANGES[p][0])) for p in ALL_PARAM_NAMES},
            sigma={p: float(np.mean(PARAM_RANGES[p][1])) for p in ALL_PARAM_NAMES},
        )

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Population:
        """Uniform draws from the paper's ranges (training)."""
        mu, sigma = {}, {}
        for p in PARAM_NAMES:
            (ml, mh), (sl, sh) = PARAM_RANGES[p]
            mu[p] = float(rng.uniform(ml, mh))
            sigma[p] = float(rng.uniform(sl, sh))
        return cls(mu=mu, sigma=sigma)

    @classmethod
    def from_flat(cls, values: Mapping[str, float], base: Population | None = None) -> Population:
        """From ``{"mu_nu_ped": .., "sigma_nu_ped": ..}``; missing keys come from ``base``."""
        b = base or cls.midpoint()
        mu, sigma = dict(b.mu), dict(b.sigma)
        known = set(population_keys())
        for k, v in values.items():
            if k not in known:
                raise ValueError(f"unknown population parameter {k!r}; known: {sorted(known)}")
            kind, name = k.split("_", 1)
            (mu if kind == "mu" else sigma)[name] = float(v)
        return cls(mu=mu, sigma=sigma)

    @classmethod
    def from_fit_result(cls, path: str | Path) -> Population:
        """The fitted population of a fit result file (``{"best": {"mu_nu_ped": .., ...}}``, as
        ``python -m fitting.fit`` writes it). Every consumer (evaluation, export, the demo)
        reads it here, so they refuse the same bad files with the same ``ValueError``,
        which names the file."""
        p = Path(path)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{p}: cannot read fit result: {e}") from e
        best = d.get("best") if isinstance(d, dict) else None
        if not isinstance(best, dict):
            raise ValueError(f"{p}: fit result has no 'best' mapping of population parameters")
        try:
            return cls.from_flat(best)
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from e

    def with_sampled_extras(self, rng: np.random.Generator) -> Population:
        """This population with the opt-in parameters' (mu, sigma) drawn uniformly from
        their ranges (training; drawn after the episode's other numbers)."""
        mu, sigma = dict(self.mu), dict(self.sigma)
        for p in EXTRA_PARAM_NAMES:
            (ml, mh), (sl, sh) = PARAM_RANGES[p]
            mu[p], sigma[p] = float(rng.uniform(ml, mh)), float(rng.uniform(sl, sh))
        return Population(mu=mu, sigma=sigma)

    def to_flat(self) -> dict[str, float]:
        out = {}
        for p in ALL_PARAM_NAMES:
            out[f"mu_{p}"] = float(self.mu[p])
            out[f"sigma_{p}"] = float(self.sigma[p])
        return out

    def draw_individual(self, rng: np.random.Generator,
                        params: tuple[str, ...] = PARAM_NAMES) -> dict[str, float]:
        """One individual per agent from N(mu, sigma), kept above the floors.

        Values below the floor are redrawn (truncated normal) a few times, then clipped,
        so a population centred near the floor still gives a valid individual.
        ``params``: the paper's four by default; ``EXTRA_PARAM_NAMES`` for the opt-in ones.
        """
        out = {}
        for p in params:
            v = rng.normal(self.mu[p], self.sigma[p])
            for _ in range(20):
                if v >= PARAM_FLOORS[p]:
                    break
                v = rng.normal(self.mu[p], self.sigma[p])
            out[p] = float(max(v, PARAM_FLOORS[p]))
        return out
