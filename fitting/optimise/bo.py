"""Bayesian optimisation of a black-box objective with a checkpoint and an exact resume.

The fitting of the population parameters (paper, Methods, "Fitting of non-policy
parameters") is ``skopt.gp_minimize`` with Expected Improvement over a box. This
module wraps it for long runs and knows nothing about pedestrians: the objective is
any callable ``f(params: dict[str, float]) -> float``, so the loop, checkpoint,
resume, progress bar and timing are testable on a quadratic.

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
"""

from __future__ import annotations

import contextlib
import json
import math
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pedmujoco.tools.atomic import atomic_write_text

CHECKPOINT_VERSION = 1

ObjectiveFn = Callable[[dict[str, float]], float]


@dataclass(frozen=True)
class BOSettings:
    """Settings of one ``gp_minimize`` run (all of them go into the checkpoint)."""

    n_calls: int = 500
    """Objective evaluations in total, the initial random ones included (paper: 500)."""
    n_initial: int = 100
    """Initial uniform random points before the GP drives the search (paper: 100)."""
    seed: int = 0
    """``random_state`` of gp_minimize: initial points, GP restarts, acquisition samples."""
    acq_func: str = "EI"
    """Acquisition function (paper: Expected Improvement)."""
    xi: float = 0.01
    """EI exploration margin, in objective units (skopt default)."""
    acq_optimizer: str = "sampling"
    """How EI is maximised: "sampling" (best of ``n_points`` random points) or "lbfgs"
    (that, then L-BFGS from the best few). "sampling" keeps 500 iterations in budget on
    2 cores (see bench/fit_speed.py and docs/fitting.md)."""
    n_points: int = 2000
    """Random candidate points EI is evaluated at, per iteration. Cost ~ n_points x n^2
    (n = points so far): 10000 (skopt's default) took 3.2 s an iteration at n = 500."""
    n_restarts_optimizer: int = 5
    """L-BFGS restarts of the acquisition (only with acq_optimizer="lbfgs")."""
    gp_restarts: int = 0
    """Extra random restarts of the GP's kernel hyper-parameter fit (skopt's own GP uses
    2). Each restart is a full L-BFGS of the marginal likelihood: at n = 500 points a fit
    took 13.5 s with 2 restarts and 2.6 s with none, and the fit is redone every
    iteration. With 0 the fit starts from the kernel's initial values only."""
    gp_refit_every: int = 10
    """Optimise the GP's kernel hyper-parameters on every k-th GP fit only; the fits in
    between condition on all points with the last fitted ones (``fitting.optimise.gp_refit``).
    1 = skopt's behaviour (a full L-BFGS of the marginal likelihood every iteration, 2.6 s
    at n = 500, four fifths of a 500-iteration fit; docs/fitting.md "Speed")."""
    noise: str | float = "gaussian"
    """GP observation noise: "gaussian" learns it (the objective is a Monte-Carlo
    estimate, so it is noisy even with common random numbers)."""

    def __post_init__(self) -> None:
        if self.n_calls < 1:
            raise ValueError(f"n_calls (--iters) must be >= 1, got {self.n_calls}")
        if not 1 <= self.n_initial <= self.n_calls:
            raise ValueError(
                f"n_initial (--initial) must be in [1, n_calls={self.n_calls}], got {self.n_initial}"
            )
        if self.acq_optimizer not in ("sampling", "lbfgs"):
            raise ValueError(f"acq_optimizer must be 'sampling' or 'lbfgs', got {self.acq_optimizer!r}")
        if self.gp_restarts < 0:
            raise ValueError(f"gp_restarts must be >= 0, got {self.gp_restarts}")
        if self.n_points < 1:
            raise ValueError(f"n_points must be >= 1, got {self.n_points}")
        if self.gp_refit_every < 1:
            raise ValueError(f"gp_refit_every must be >= 1, got {self.gp_refit_every}")


@dataclass(frozen=True)
class Evaluation:
    """One objective evaluation: the parameters asked and the value returned."""

    params: dict[str, float]
    nll: float


@dataclass
class BOResult:
    """The outcome of a run. ``best`` is the evaluated point with the lowest value
    (not the GP's predicted minimum: that one was never simulated)."""

    names: list[str]
    best: dict[str, float]
    nll: float
    evaluations: list[Evaluation]
    timing_s: dict[str, float] = field(default_factory=dict)
    """Wall time split: "objective" (rollouts + scoring), "optimiser" (GP fits and the
    acquisition, i.e. everything gp_minimize does itself), "checkpoint", "replay"."""
    optimiser_s: list[float] = field(default_factory=list)
    """Optimiser wall time (s) around each evaluation (replayed ones: 0): the GP's cost
    grows with the number of points; this shows how."""

    def to_json(self) -> dict[str, Any]:
        """The ``result.json`` shape: {"best": .., "nll": .., "evaluations": [..]}."""
        return {
            "best": dict(self.best),
            "nll": self.nll,
            "evaluations": [{"params": dict(e.params), "nll": e.nll} for e in self.evaluations],
        }


class CheckpointMismatch(ValueError):
    """The checkpoint does not belong to this run (other settings or objective), or the
    replay did not reproduce it; resuming would not give the uninterrupted result."""


def check_bounds(bounds: Mapping[str, tuple[float, float]]) -> None:
    """Finite, strictly increasing bounds (the physical check lives with the parameters)."""
    for name, (lo, hi) in bounds.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"bounds of {name}: need finite low < high, got ({lo}, {hi})")


def _header(names: Sequence[str], bounds: Mapping[str, tuple[float, float]], settings: BOSettings,
            context: Mapping[str, Any]) -> dict[str, Any]:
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


class _Recorder:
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


@contextlib.contextmanager
def _one_blas_thread_quiet() -> Iterator[None]:
    """One BLAS thread and no sklearn ConvergenceWarning while gp_minimize runs.

    One thread: the GP's matrices are at most n_calls x n_calls, far too small to gain
    from threads, and on 2 loaded cores a multi-threaded OpenBLAS spins in them
    (measured: cho_solve of a 60x60 system took 21 ms instead of 0.1 ms). It also fixes
    the floating-point reduction order, which the bit-identical resume relies on.
    Warnings: kernel hyper-parameters at a bound are common with a rough objective,
    say nothing the convergence plot does not, and would drown the progress bar.
    """
    from sklearn.exceptions import ConvergenceWarning  # deferred with skopt: heavy (~1 s)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        yield


def minimise(
    objective: ObjectiveFn,
    bounds: Mapping[str, tuple[float, float]],
    settings: BOSettings = BOSettings(),
    checkpoint: Path | None = None,
    resume: bool = False,
    context: Mapping[str, Any] | None = None,
    progress: bool = True,
    desc: str = "BO",
) -> BOResult:
    """Minimise ``objective`` over the box ``bounds`` with gp_minimize (EI).

    ``checkpoint``: a JSON file rewritten atomically after every evaluation.
    ``resume``: continue from it (bit-identical to an uninterrupted run; module doc).
    ``context``: whatever else defines the objective (data file, run dir, repeats...);
    stored in the checkpoint and checked on resume, so a checkpoint of another fit is
    refused instead of silently mixed in. An empty ``bounds`` is refused: with nothing
    to fit, the caller evaluates the objective once itself.
    """
    from skopt import gp_minimize  # deferred: importing skopt costs ~1 s
    from skopt.utils import cook_estimator, normalize_dimensions
    from tqdm.auto import tqdm

    from fitting.optimise.gp_refit import RefitSchedule, ScheduledGP  # deferred with skopt (it imports it)

    names = list(bounds)
    if not names:
        raise ValueError("nothing to optimise: bounds is empty")
    check_bounds(bounds)
    header = _header(names, bounds, settings, context or {})
    replay: list[Evaluation] = []
    if resume:
        if checkpoint is None:
            raise ValueError("resume needs a checkpoint path")
        if checkpoint.exists():
            replay = load_checkpoint(checkpoint, header)[: settings.n_calls]
    if len(replay) == settings.n_calls:
        # Finished run: the result is a function of the evaluations alone, no replay needed.
        i_best = int(np.argmin([e.nll for e in replay]))
        return BOResult(names, dict(replay[i_best].params), replay[i_best].nll, replay,
                        {"objective": 0.0, "optimiser": 0.0, "checkpoint": 0.0, "replay": 0.0,
                         "total": 0.0})
    rec = _Recorder(objective, names, replay)
    timing = {"checkpoint": 0.0}
    bar = tqdm(total=settings.n_calls, desc=desc, disable=not progress, dynamic_ncols=True)
    best = [math.inf]
    per_iter: list[float] = []
    last = {"t": 0.0, "obj": 0.0, "ck": 0.0}

    def on_iteration(res: Any) -> bool:
        y = rec.evaluations[-1].nll
        best[0] = min(best[0], y)
        replaying = len(rec.evaluations) <= len(replay)
        bar.set_postfix_str(f"best={best[0]:.4g}" + (" (replay)" if replaying else ""), refresh=False)
        bar.update(1)
        if checkpoint is not None and not replaying:
            t0 = time.perf_counter()
            doc = dict(header)
            doc["evaluations"] = [asdict(e) for e in rec.evaluations]
            atomic_write_text(checkpoint, json.dumps(doc))
            timing["checkpoint"] += time.perf_counter() - t0
        now = time.perf_counter()
        if not replaying:
            per_iter.append(now - last["t"] - (rec.objective_s - last["obj"])
                            - (timing["checkpoint"] - last["ck"]))
        else:
            per_iter.append(0.0)
        last.update(t=now, obj=rec.objective_s, ck=timing["checkpoint"])
        if len(rec.evaluations) == len(replay):
            timing["replay"] = time.perf_counter() - t_start
        return False

    dims = [(float(bounds[n][0]), float(bounds[n][1])) for n in names]
    # skopt's own GP (Matern 5/2 with per-dimension length scales, a constant and a
    # learned white-noise term, normalised y), with its hyper-parameter restarts ours.
    gp = cook_estimator("GP", space=normalize_dimensions(dims), random_state=settings.seed,
                        noise=settings.noise)
    gp.set_params(n_restarts_optimizer=settings.gp_restarts)
    if settings.gp_refit_every > 1:  # the same GP, hyper-parameters optimised every k-th fit
        gp = ScheduledGP(**gp.get_params(deep=False), schedule=RefitSchedule(settings.gp_refit_every))
    t_start = time.perf_counter()
    last["t"] = t_start
    try:
        with _one_blas_thread_quiet():
            gp_minimize(
                rec,
                dims,
                base_estimator=gp,
                n_calls=settings.n_calls,
                n_initial_points=settings.n_initial,
                initial_point_generator="random",
                acq_func=settings.acq_func,
                acq_optimizer=settings.acq_optimizer,
                n_points=settings.n_points,
                n_restarts_optimizer=settings.n_restarts_optimizer,
                xi=settings.xi,
                noise=settings.noise,
                random_state=settings.seed,
                callback=[on_iteration],
                model_queue_size=1,  # keep only the last GP: 500 of them would hold ~1 GB
            )
    finally:
        bar.close()
    total = time.perf_counter() - t_start
    timing["objective"] = rec.objective_s
    timing.setdefault("replay", 0.0)
    timing["optimiser"] = max(total - rec.objective_s - timing["checkpoint"], 0.0)
    timing["total"] = total
    evals = rec.evaluations
    i_best = int(np.argmin([e.nll for e in evals]))
    return BOResult(names, dict(evals[i_best].params), evals[i_best].nll, evals, timing, per_iter)
