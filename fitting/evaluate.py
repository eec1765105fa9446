"""The paper's evaluation report: ``python -m fitting.evaluate``.

    python -m fitting.evaluate --data /tmp/dut.csv --model human=replay \\
        --model VMC=runs/vmc --fit VMC=runs/vmc_fit/result.json --model BC=runs/bc --out report/

For every model, ``--repeats`` (5) rollouts of every real pair, full length, from the
pair's observed start (paper, Results), scored against the real pairs:

- ``table.md`` / ``table.json``: the paper's Table 2 (composite NLL, ADE, FDE per
  model; ADE/FDE are the mean of the pedestrian's and the vehicle's, per-agent values
  in ``details``), per-feature NLL and KS, outcome shares, the Waymo-style reverse
  view, and the population each model was scored at;
- figures: ``distributions.png`` (four key metrics, KS per panel),
  ``distributions_all.png`` (every feature), ``trajectories.png`` (one pair per real
  outcome), ``trajectories_<model>.png`` (all pairs), ``speed_profiles.png``,
  ``gaze.png`` (models with gaze), ``target_accel.png`` (models with the driver low-pass).

Model specs (``--model NAME=SPEC``):

- ``replay``: the real data itself (ADE = FDE = 0; the best possible scores);
- a BC output folder (holds ``bc.json``; ``training.bc.pipeline.load_bc``);
- a SAC run folder (``training.loader.load_run``); when NAME is a variant name
  (NC, MC, VC, VMC, ...) the run must be of that variant;
- ``constant:VARIANT`` / ``random:VARIANT``: built-in reference policies (smoke tests).

RL models are scored at a fixed population: ``--fit NAME=result.json`` (the fitter's
``{"best": {mu_nu_ped: ..}}``), else the midpoint of the paper's ranges.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from data.canonical.load import load_set
from fitting.evaluation.models import EvaluationError, model_specs, parse_pairs
from fitting.evaluation.report import evaluate
from pedmujoco.sim.config import INITIAL_BELIEFS
from pedmujoco.tools.destinations import check_out_folder
from training.runfolder.run_dir import refuse_run_folder


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fitting.evaluate", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="canonical CSV (with its .meta.json beside it)")
    ap.add_argument("--model", action="append", default=[], metavar="NAME=SPEC",
                    help="replay | BC folder | SAC run folder | constant:VARIANT | random:VARIANT")
    ap.add_argument("--fit", action="append", default=[], metavar="NAME=result.json",
                    help="score model NAME at the population of this fit result")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--repeats", type=int, default=5, help="rollouts per pair (paper: 5)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the rollouts' episode seeds")
    ap.add_argument("--deterministic", action="store_true", help="deterministic policy actions")
    ap.add_argument("--no-figures", action="store_true", help="tables only")
    ap.add_argument("--initial-belief", default=None, choices=INITIAL_BELIEFS,
                    help="the pedestrian's belief at a rollout's start: a look at the vehicle, or the "
                         "paper's literal gaze 0 (docs/environment.md \"Initial belief\"); default: "
                         "each run's own, the one it was trained with")
    a = ap.parse_args(argv)
    try:
        if not a.model:
            raise EvaluationError("give at least one --model NAME=SPEC")
        if a.repeats < 1:
            raise EvaluationError(f"--repeats must be >= 1, got {a.repeats}")
        refuse_run_folder(a.out, "--out")
        check_out_folder(a.out, "--out")  # before any rollout: new or empty, writable
        data = load_set(a.data)
        fits = dict(parse_pairs(a.fit, "fit"))
        model_pairs = parse_pairs(a.model, "model")
        specs = model_specs(data, model_pairs, fits)
        evaluate(data, specs, Path(a.out), a.repeats, a.seed, a.deterministic, not a.no_figures, a.data,
                 a.initial_belief)
    except (EvaluationError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(Path(a.out, "table.md").read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
