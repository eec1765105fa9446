"""Speed of the population fit: the paper's 500 iterations (100 random) on DUT.

    .venv/bin/python bench/fit_speed.py --run RUN_DIR --data DUT.csv [--iters 500]
        [--initial 100] [--repeats 5] [--out DIR (default: a new temporary folder)] [--compare] [--seed 0]

Runs ``python -m fitting.fit`` in-process and prints the wall time, the split between
rollouts+scoring ("objective") and gp_minimize's own work ("optimiser": GP fits and
the acquisition), how the optimiser's time per iteration grows with the number of
points, and the best NLL. ``--compare`` runs two settings one after the other in the
same process, the current defaults ("new") and the settings before issue 16 ("old":
the GP's kernel hyper-parameters optimised at every iteration, ``--gp-refit-every 1``),
and prints both times, both best NLLs and the speed-up. Target (issue 16): 500
iterations on the 89 DUT pairs in at most 6 minutes on 2 cores.
Extra arguments after ``--`` go to fitting.fit for every setting (e.g. ``-- --gp-restarts 2``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fitting.fit import main as fit_main

OLD = ["--gp-refit-every", "1"]  # the settings before issue 16 (the rest are unchanged)


def run_one(a: argparse.Namespace, out: Path, extra: list[str]) -> dict[str, Any] | None:
    """One fit; prints its figures and returns them (None if the fit failed)."""
    t0 = time.perf_counter()
    rc = fit_main(["--run", a.run, "--data", a.data, "--iters", str(a.iters), "--initial",
                   str(a.initial), "--repeats", str(a.repeats), "--seed", str(a.seed), "--out", str(out),
                   "--no-progress", *extra])
    wall = time.perf_counter() - t0
    if rc:
        return None
    info = json.loads(Path(out, "fit.json").read_text(encoding="utf-8"))
    t = info["timing_s"]
    per = np.asarray(info["optimiser_s_per_evaluation"])
    n = len(per)
    nll = json.loads(Path(out, "result.json").read_text(encoding="utf-8"))["nll"]
    print(f"\nfit of {info['variant']} ({len(info['fitted'])} parameters), {n} evaluations, "
          f"repeats {a.repeats}, seed {a.seed}, settings {info['settings']}")
    print(f"wall {wall / 60:.1f} min = objective {t['objective'] / 60:.1f} min "
          f"({t['objective'] / n:.2f} s/evaluation) + optimiser {t['optimiser'] / 60:.1f} min "
          f"+ checkpoints {t['checkpoint']:.1f} s + setup {wall - t['total']:.1f} s; best NLL {nll:.4f}")
    for k in sorted({min(x, n) for x in (a.initial + 1, 150, 200, 300, 400, n)}):
        lo = max(k - 10, 0)
        print(f"  optimiser s/iteration around evaluation {k}: {per[lo:k].mean():.2f}")
    sys.stdout.flush()
    return {"wall_s": wall, "nll": nll}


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
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None,
                    help="new or empty folder; each setting fits into DIR/<name>")
    ap.add_argument("--compare", action="store_true", help="run the new and the old settings")
    ap.add_argument("--old-only", action="store_true", help="run the old settings only")
    a = ap.parse_args(argv)
    if a.out is None:
        a.out = tempfile.mkdtemp(prefix="fit_speed_")
    settings = [("old", OLD)] if a.old_only else [("new", [])] + ([("old", OLD)] if a.compare else [])
    res = {}
    for name, flags in settings:
        print(f"=== {name} settings {' '.join(flags) or '(defaults)'}")
        r = run_one(a, Path(a.out, name), [*flags, *extra])
        if r is None:
            return 1
        res[name] = r
    if len(res) == 2:
        new, old = res["new"], res["old"]
        print(f"\nnew {new['wall_s'] / 60:.1f} min, best NLL {new['nll']:.4f}; old {old['wall_s'] / 60:.1f} "
              f"min, best NLL {old['nll']:.4f}; speed-up {old['wall_s'] / new['wall_s']:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
