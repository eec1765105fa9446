"""Bayesian optimisation of a black-box objective with a checkpoint and an exact resume.

The fitting of the population parameters (paper, Methods, "Fitting of non-policy
parameters") is ``skopt.gp_minimize`` with Expected Improvement over a box. This
module wraps it for long runs and knows nothing about pedestrians: the objective is
any callable ``f(params: dict[str, float]) -> float``, so the loop, checkpoint,
resume, progress bar and timing are testable on a quadratic.

Resume replays the checkpoint instead of continuing from ``x0``/``y0``, so that the result
is bit-identical to an uninterrupted run; why, and the checkpoint itself, are
``fitting.optimise.bo_checkpoint``. The settings and the box are ``fitting.optimise.bo_settings``.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fitting.optimise.bo_checkpoint import (
    Evaluation,
    ObjectiveFn,
    Recorder,
    checkpoint_header,
    load_checkpoint,
)
from fitting.optimise.bo_settings import BOSettings, check_bounds
from pedmujoco.tools.atomic import atomic_write_text

DEFAULT_SETTINGS = BOSettings()
"""``minimise``'s settings when none are given: one frozen instance, as a default argument is."""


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
    settings: BOSettings = DEFAULT_SETTINGS,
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
    header = checkpoint_header(names, bounds, settings, context or {})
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
    rec = Recorder(objective, names, replay)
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
