"""Start-state model: a Gaussian KDE (Scott's rule) over the pairs' start states.

The paper (Methods, "State space") trains from a KDE fitted to the start states of
the real interactions, so that training covers the situations the model is later
judged on. A KDE spills over physical limits (negative speeds, a pedestrian already
past the lane, a vehicle downstream), so samples outside the bounds are rejected
and redrawn; the bounds are named arguments and follow the scenario's extent
(:meth:`PhysicalBounds.from_extent`). Data outside the bounds are counted per feature
(:meth:`PhysicalBounds.outside`) so that training can refuse or report them instead of
truncating silently. A feature constant in the data (everyone standing, one speed) has no
density: it is held fixed at its value (:attr:`StartStateKDE.fixed`) and left out of the
KDE. The object satisfies ``pedmujoco.world.start_states.StartSampler`` and can be handed to
``CrossingEnv``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import gaussian_kde

from data.canonical.load import InteractionSet, Pair
from data.derived.splits import segments
from pedmujoco.world.extent import ScenarioExtent
from pedmujoco.world.start_states import StartState, heading_towards_crossing

DEFAULT_FEATURES: tuple[str, ...] = ("ped_x", "ped_y", "ped_speed", "veh_x", "veh_speed")
OPTIONAL_FEATURES: tuple[str, ...] = ("ped_heading", "veh_accel")


#: Relative spread (std / (|mean| + 1)) below which a feature counts as constant in the data.
CONSTANT_TOL = 1e-9


@dataclass(frozen=True)
class PhysicalBounds:
    """Closed bounds a start state must satisfy (crossing frame, SI units). The defaults are
    the default extent's (``veh_x``, ``veh_speed``, ``ped_x``) and the action ranges."""

    ped_speed: tuple[float, float] = (0.0, 2.5)  # m/s, the pedestrian action range
    veh_speed: tuple[float, float] = (0.0, 20.0)  # m/s
    veh_x: tuple[float, float] = (0.0, 30.0)  # m, vehicle upstream of the crossing
    ped_x: tuple[float, float] = (-20.0, 20.0)  # m, the paper's 20 m pedestrian zone
    ped_y_max: float = 0.0  # m, pedestrian on the near side of the vehicle's lane centre
    ped_heading: tuple[float, float] = (-np.pi / 2, np.pi / 2)  # rad, moving towards +y
    veh_accel: tuple[float, float] = (-5.0, 3.0)  # m/s^2, the driver's action range

    @classmethod
    def from_extent(cls, e: ScenarioExtent) -> PhysicalBounds:
        """The bounds of the scenario ``e``: vehicle 0 < veh_x <= approach_length, speed up
        to veh_speed_limit, pedestrian |ped_x| <= ped_zone; the rest physical."""
        return cls(veh_speed=(0.0, e.veh_speed_limit), veh_x=(0.0, e.approach_length),
                   ped_x=(-e.ped_zone, e.ped_zone))

    def violations(self, s: StartState) -> list[str]:
        """The features of ``s`` outside the bounds (empty: valid)."""
        out = []
        if not self.ped_speed[0] <= s.ped_speed <= self.ped_speed[1]:
            out.append("ped_speed")
        if not self.veh_speed[0] <= s.veh_speed <= self.veh_speed[1]:
            out.append("veh_speed")
        if not self.veh_x[0] < s.veh_x <= self.veh_x[1]:
            out.append("veh_x")
        if not self.ped_x[0] <= s.ped_x <= self.ped_x[1]:
            out.append("ped_x")
        if not s.ped_y <= self.ped_y_max:
            out.append("ped_y")
        if not self.ped_heading[0] < s.ped_heading < self.ped_heading[1]:
            out.append("ped_heading")
        if not self.veh_accel[0] <= s.veh_accel <= self.veh_accel[1]:
            out.append("veh_accel")
        return out

    def valid(self, s: StartState) -> bool:
        return not self.violations(s)

    def outside(self, states: Iterable[StartState]) -> dict[str, int]:
        """Per feature, how many of ``states`` lie outside the bounds (features with none omitted)."""
        counts: dict[str, int] = {}
        for s in states:
            for name in self.violations(s):
                counts[name] = counts.get(name, 0) + 1
        return counts

    def describe(self, name: str) -> str:
        """The bound of feature ``name`` as text, for messages."""
        if name == "ped_y":
            return f"<= {self.ped_y_max} m"
        lo, hi = getattr(self, name)
        if name == "veh_x":
            return f"({lo:g}, {hi:g}] m"
        return f"[{lo:g}, {hi:g}]"


def describe_outside(counts: dict[str, int], n: int, bounds: PhysicalBounds) -> str:
    """'3 of 60 start states have veh_x outside [0, 30]; ...' (the training error and the
    evaluation warning say the same)."""
    return "; ".join(f"{k} of {n} start states have {name} outside {bounds.describe(name)}"
                     for name, k in counts.items())


class StartStateKDE:
    """KDE over start states; ``sample(rng)`` returns a physically valid StartState.

    Features not modelled take a fixed value: the pedestrian heads towards the
    crossing point (as the embedded sampler does) and the vehicle's acceleration is 0.
    Features constant in the data are held at their value (``fixed``, name -> value) and
    the KDE runs over the others (``features``); a KDE that still fails names them.
    """

    def __init__(
        self,
        states: Sequence[StartState],
        features: Sequence[str] = DEFAULT_FEATURES,
        bounds: PhysicalBounds | None = None,
        max_tries: int = 10_000,
    ) -> None:
        unknown = set(features) - set(DEFAULT_FEATURES) - set(OPTIONAL_FEATURES)
        if unknown:
            raise ValueError(f"unknown KDE feature(s) {sorted(unknown)}")
        self.bounds = bounds or PhysicalBounds()
        self.max_tries = max_tries
        asked = tuple(features)
        data = np.array([[getattr(s, f) for f in asked] for s in states], dtype=float).reshape(-1, len(asked))
        if len(data) < 2:
            raise ValueError(f"start-state KDE needs at least 2 start states, got {len(data)}")
        spread = data.std(axis=0) / (np.abs(data.mean(axis=0)) + 1.0)
        constant = spread <= CONSTANT_TOL
        self.fixed: dict[str, float] = {f: float(data[0, j]) for j, f in enumerate(asked) if constant[j]}
        self.features = tuple(f for j, f in enumerate(asked) if not constant[j])
        data = data[:, ~constant]
        if self.features and len(data) <= len(self.features):
            raise ValueError(
                f"KDE over {len(self.features)} features ({', '.join(self.features)}) needs more "
                f"than {len(self.features)} start states, got {len(data)}"
            )
        self.data = data
        self.kde: gaussian_kde | None = None
        if self.features:
            try:
                self.kde = gaussian_kde(data.T, bw_method="scott")
            except np.linalg.LinAlgError as e:
                raise ValueError(
                    f"start-state KDE over {', '.join(self.features)} failed ({e}): some of these "
                    "features are linearly dependent in the data (e.g. one a multiple of another)"
                ) from e

    @classmethod
    def from_pairs(cls, pairs: Iterable[Pair], index: int = 0, **kw) -> StartStateKDE:  # type: ignore[no-untyped-def]
        return cls([p.start_state(index) for p in pairs], **kw)

    @classmethod
    def from_set(cls, s: InteractionSet, index: int = 0, **kw) -> StartStateKDE:  # type: ignore[no-untyped-def]
        """KDE over the start state (sample ``index``) of every pair in ``s``."""
        return cls.from_pairs(s.pairs, index=index, **kw)

    @classmethod
    def from_segment_starts(cls, s: InteractionSet | Iterable[Pair], seg_s: float = 2.0,
                            **kw) -> StartStateKDE:  # type: ignore[no-untyped-def]
        """KDE over the start state of every ``seg_s`` segment of every pair (``data.derived.splits.
        segments``: t = 0, 2 s, 4 s, ...), the states fitting starts its rollouts from.

        Why: fitting judges the model from every segment start, two thirds of which lie
        inside a pair (the vehicle slower and nearer, the pedestrian at the kerb), so training
        must start episodes there too (docs/environment.md "Start states")."""
        segs = segments(s, seg_s)
        if not segs:
            raise ValueError(f"start-state KDE: no pair is at least {seg_s} s long")
        return cls([g.start_state() for g in segs], **kw)

    def _state(self, row: np.ndarray) -> StartState:
        v = dict(zip(self.features, (float(x) for x in row), strict=True))
        v.update(self.fixed)
        if "ped_heading" not in v:
            v["ped_heading"] = heading_towards_crossing(v["ped_x"], v["ped_y"])
        v.setdefault("veh_accel", 0.0)
        return StartState(**v)

    def sample(self, rng: np.random.Generator) -> StartState:
        """One valid start state (rejection sampling from the KDE)."""
        return self.sample_n(rng, 1)[0]

    def sample_n(self, rng: np.random.Generator, n: int) -> list[StartState]:
        out: list[StartState] = []
        tries = 0
        while len(out) < n:
            batch = max(16, 2 * (n - len(out)))
            tries += batch
            rows = (self.kde.resample(batch, seed=rng).T if self.kde is not None
                    else np.empty((batch, 0)))
            for row in rows:
                s = self._state(row)
                if self.bounds.valid(s):
                    out.append(s)
                    if len(out) == n:
                        break
            if tries > self.max_tries * max(n, 1) and len(out) < n:
                raise RuntimeError(
                    f"KDE rejection sampling: only {len(out)} of {n} valid states in {tries} "
                    f"draws; the data lie outside the physical bounds?"
                )
        return out
