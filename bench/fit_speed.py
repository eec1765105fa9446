"""Speed of the population fit: the paper's 500 iterations (100 random) on DUT.

    .venv/bin/python bench/fit_speed.py --run RUN_DIR --data DUT.csv [--iters 500]
        [--initial 100] [--repeats 5] [--out DIR (default: a new temporary folder)]

Runs ``python -m fitting.fit`` in-process with the default settings and prints the
wall time, the split between rollouts+scoring ("objective") and gp_minimize's own
work ("optimiser": GP fits and the acquisition), and how the optimiser's time per
iteration grows with the number of points. Budget (issue 6): 30 minutes on 2 cores.
Extra arguments after ``--`` go to fitting.fit (e.g. ``-- --gp-restarts 2``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fitting.fit import main as fit_main


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--iters", type=int, default=500)
    ap.add_argument("--initial", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None, help="new or empty folder (fitting.fit refuses others)")
    a = ap.parse_args(argv)
    if a.out is None:
        a.out = tempfile.mkdtemp(prefix="fit_speed_")
    t0 = time.perf_counter()
    rc = fit_main(["--run", a.run, "--data", a.data, "--iters", str(a.iters), "--initial",
                   str(a.initial), "--repeats", str(a.repeats), "--out", a.out, "--no-progress",
                   *extra])
    wall = time.perf_counter() - t0
    if rc:
        return rc
    info = json.loads(Path(a.out, "fit.json").read_text(encoding="utf-8"))
    t = info["timing_s"]
    per = np.asarray(info["optimiser_s_per_evaluation"])
    n = len(per)
    print(f"\nfit of {info['variant']} ({len(info['fitted'])} parameters), {n} evaluations, "
          f"repeats {a.repeats}, settings {info['settings']}")
    print(f"wall {wall / 60:.1f} min (budget 30) = objective {t['objective'] / 60:.1f} min "
          f"({t['objective'] / n:.2f} s/evaluation) + optimiser {t['optimiser'] / 60:.1f} min "
          f"+ checkpoints {t['checkpoint']:.1f} s + setup {wall - t['total']:.1f} s")
    for k in sorted({min(x, n) for x in (a.initial + 1, 150, 200, 300, 400, n)}):
        lo = max(k - 10, 0)
        print(f"  optimiser s/iteration around evaluation {k}: {per[lo:k].mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
