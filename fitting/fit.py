"""Fit the population parameters to real data by Bayesian optimisation (paper, Methods,
"Fitting of non-policy parameters"; Discussion, the 3-fold check).

    python -m fitting.fit --run RUN_DIR --data PATH [--iters 500] [--initial 100]
        [--repeats 5] [--segment 2.0] [--seed 0] [--folds 3] [--resume] --out DIR

The objective is ``fitting.evaluation.objective.Objective``: the composite NLL of ``--repeats``
rollouts per ``--segment`` s segment of the real pairs, under common random numbers
(the same episode seeds, and the same torch seed for the SAC actors' sampling, for
every candidate), minimised with ``skopt.gp_minimize`` and Expected Improvement over
the paper's ranges (``pedmujoco.humans.params.PARAM_RANGES``), for the parameters the run's
variant has (``Variant.params``). NC has none: the command then scores the policy once
and writes a result with an empty ``best``.

``--run`` may be repeated, as ``DIR`` or ``NAME=DIR`` (``DIR`` may also be
``constant:VARIANT``, the cheap test policy): every run is fitted on the same data and
segments and the runs are ranked. ``--folds K`` splits the pairs into K folds (all
segments of a pair in one fold); per fold every run is fitted on the other folds and
scored on this one. Outputs (all written atomically) and decisions: docs/fitting.md.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fitting.evaluation.objective import OBJECTIVES
from fitting.optimise.bo_settings import BOSettings
from fitting.optimise.folds import FitJob, fit


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m fitting.fit", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--run", action="append", default=[], metavar="[NAME=]RUN_DIR",
                    help="training run folder (repeat to fit and rank several); constant:VARIANT "
                         "for the cheap test policy")
    ap.add_argument("--data", required=True, help="canonical CSV (its .meta.json beside it)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--iters", type=int, default=500, help="objective evaluations in total (paper: 500)")
    ap.add_argument("--initial", type=int, default=100, help="initial random points (paper: 100)")
    ap.add_argument("--repeats", type=int, default=5, help="rollouts per segment (paper: 5)")
    ap.add_argument("--segment", type=float, default=2.0, help="segment length, s (paper: 2)")
    ap.add_argument("--seed", type=int, default=0, help="optimiser and rollout seed (common random numbers)")
    ap.add_argument("--objective", default="nll", choices=OBJECTIVES,
                    help="nll: the paper's composite NLL (model samples under the real KDE); "
                         "reverse: real values under the model's histograms; bounded: the forward NLL "
                         "with the density floored 3 bandwidths past the real data (docs/fitting.md)")
    ap.add_argument("--folds", type=int, default=None, help="K-fold check over pairs (paper: 3)")
    ap.add_argument("--fold-seed", type=int, default=0, help="seed of the fold assignment")
    ap.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    ap.add_argument("--bound", action="append", default=[], metavar="NAME=LOW:HIGH",
                    help="override one bound (within the physical range)")
    ap.add_argument("--acq-optimizer", default="sampling", choices=["sampling", "lbfgs"], help="EI maximiser")
    ap.add_argument("--n-points", type=int, default=BOSettings.n_points,
                    help="candidate points EI is evaluated at per iteration")
    ap.add_argument("--gp-restarts", type=int, default=BOSettings.gp_restarts,
                    help="extra restarts of the GP hyper-parameter fit")
    ap.add_argument("--gp-refit-every", type=int, default=BOSettings.gp_refit_every,
                    help="optimise the GP's kernel hyper-parameters on every k-th iteration only")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        summary = fit(FitJob(**vars(a)))
    except (ValueError, OSError) as e:  # FitError, DataFormatError, RunError, CheckpointMismatch
        print(f"error: {e}", file=sys.stderr)
        return 2
    for label, s in summary["runs"].items():
        if "nll" in s:
            print(f"{label} ({s['variant']}): NLL {s['nll']:.4f} at {s['best']}")
        else:
            print(f"{label} ({s['variant']}): validation NLL {s['test_nll_mean']:.4f} ± "
                  f"{s['test_nll_sd']:.4f} over {len(s['test_nll'])} folds")
    print("ranking:", " < ".join(summary["ranking"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
