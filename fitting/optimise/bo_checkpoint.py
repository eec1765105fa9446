"""The checkpoint of a Bayesian optimisation run and the objective that replays it, so
that a resumed run is bit-identical to an uninterrupted one.

Why resume replays instead of continuing from ``x0``/``y0``: handing the told points
to a fresh ``gp_minimize`` through ``x0``/``y0`` gives a *different* run, because the
optimiser's random stream (initial points, GP hyper-parameter restarts, acquisition
samples) would start from the seed again at point k instead of where it was. Here
resume re-runs ``gp_minimize`` from the same seed with the same settings, and the
objective answers the first k calls from the checkpoint (checking that each asked
point is bit-for-bit the stored one) without evaluating anything. The optimiser thus
walks through exactly the states of the uninterrupted run, and the final result is
bit-identical. The price is re-fitting the k GPs (the GP part of the run's time, no
rollouts); a mismatch (different settings, library version or BLAS) is an error, not
a silent divergence.

Why its own module: what a checkpoint holds, how it is checked against the run that
reads it, and the replay are one contract; the loop (``fitting.optimise.bo``) only
writes the checkpoint after each evaluation and hands ``Recorder`` to gp_minimize.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fitting.optimise.bo_settings import BOSettings

CHECKPOINT_VERSION = 1

ObjectiveFn = Callable[[dict[str, float]], float]


@dataclass(frozen=True)
class Evaluation:
    """One objective evaluation: the parameters asked and the value returned."""

    params: dict[str, float]
    nll: float


class CheckpointMismatch(ValueError):
    """The checkpoint does not belong to this run (other settings or objective), or the
    replay did not reproduce it; resuming would not give the uninterrupted result."""


def checkpoint_header(names: Sequence[str], bounds: Mapping[str, tuple[float, float]],
                      settings: BOSettings, context: Mapping[str, Any]) -> dict[str, Any]:
    """What identifies a run in its checkpoint: every field is checked on resume."""
    return {
        "version": CHECKPOINT_VERSION,
        "names": list(names),
        "bounds": {n: [float(bounds[n][0]), float(bounds[n][1])] for n in names},
        "settings": asdict(settings),
        "context": dict(context),
    }


def load_checkpoint(path: Path, header: Mapping[str, Any]) -> list[Evaluation]:
    """The evaluations stored in ``path``, after checking it was written by the same run."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointMismatch(f"{path}: cannot read checkpoint: {e}") from e
    for key, want in header.items():
        got = data.get(key)
        if json.loads(json.dumps(want)) != got:
            raise CheckpointMismatch(
                f"{path}: checkpoint field {key!r} is {got!r}, this run has {want!r}; "
                "resume with the same arguments, or start afresh without --resume"
            )
    return [Evaluation({k: float(v) for k, v in e["params"].items()}, float(e["nll"]))
            for e in data.get("evaluations", [])]


class Recorder:
    """The function gp_minimize calls: answers replayed points from the checkpoint,
    evaluates new ones, and times both."""

    def __init__(self, objective: ObjectiveFn, names: list[str], replay: list[Evaluation]) -> None:
        self.objective = objective
        self.names = names
        self.replay = replay
        self.evaluations: list[Evaluation] = []
        self.objective_s = 0.0

    def __call__(self, x: Sequence[float]) -> float:
        params = {n: float(v) for n, v in zip(self.names, x, strict=True)}
        i = len(self.evaluations)
        if i < len(self.replay):
            stored = self.replay[i]
            if stored.params != params:
                raise CheckpointMismatch(
                    f"resume: evaluation {i} asked {params}, the checkpoint has {stored.params}; "
                    "the optimiser did not retrace the interrupted run (changed settings, skopt, "
                    "scikit-learn or BLAS?), so resuming cannot reproduce it"
                )
            self.evaluations.append(stored)
            return stored.nll
        t0 = time.perf_counter()
        y = float(self.objective(dict(params)))
        self.objective_s += time.perf_counter() - t0
        if not math.isfinite(y):
            raise ValueError(f"objective returned {y} at {params}; it must be finite")
        self.evaluations.append(Evaluation(params, y))
        return y
