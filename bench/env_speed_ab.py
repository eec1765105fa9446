"""This checkout's environment speed against another's, in one run (issue 29's check).

    python bench/env_speed_ab.py OTHER_CHECKOUT [--rounds 6] [--steps 20000] [--variants NC,VMC]

Why a bench of its own: on a shared 2-core machine two runs of ``bench/env_speed.py`` made
minutes apart differ by 10-40 % with nothing changed (the neighbours change), so a 5 %
comparison must interleave the two trees. Each round runs ``bench/env_speed.py --repeats 1``
of this checkout, then of OTHER_CHECKOUT (the order alternates between rounds), each in a
fresh interpreter with its tree first on ``PYTHONPATH``; per tree and figure the best
round counts, as ``timeit`` reports. The other tree runs its own copy of the bench, so an
old checkout (another import layout) is measured as it was.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FIGURES = ("CrossingEnv", "BatchSim")


def one_round(tree: Path, args: argparse.Namespace) -> dict[str, tuple[float, float]]:
    """variant -> (CrossingEnv steps/s, BatchSim steps/s) of one ``env_speed.py`` run in ``tree``."""
    bench = tree / "bench" / "env_speed.py"
    if not bench.is_file():
        raise SystemExit(f"error: {tree}: no bench/env_speed.py (is it a pedmujoco checkout?)")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    # a bench with the context case (issue 31) measures it too unless told not to: here only
    # the figures both trees have are compared
    no_context = ["--context-k", "0"] if "--context-k" in bench.read_text() else []
    r = subprocess.run([sys.executable, str(bench), "--repeats", "1", "--steps", str(args.steps),
                        "--batch", str(args.batch), "--variants", args.variants, *no_context],
                       cwd=tree, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"error: {bench} failed:\n{r.stderr[-2000:]}")
    out = {}
    for line in r.stdout.splitlines()[1:]:
        cols = line.split()
        if len(cols) >= 4:  # variant, CrossingEnv best, its median, BatchSim[, context columns]
            out[cols[0]] = (float(cols[1]), float(cols[3]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path, help="another pedmujoco checkout (e.g. a git worktree of main)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--variants", default="NC,MC,VC,VMC")
    args = ap.parse_args()
    trees = {"this": HERE, "other": args.other.resolve()}
    best: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
    for i in range(args.rounds):
        for name in (("this", "other") if i % 2 == 0 else ("other", "this")):
            for v, figs in one_round(trees[name], args).items():
                cur = best[name].setdefault(v, [0.0, 0.0])
                best[name][v] = [max(a, b) for a, b in zip(cur, figs, strict=True)]
    print(f"this: {trees['this']}\nother: {trees['other']}\nbest of {args.rounds} alternating rounds")
    print(f"{'variant':<8}" + "".join(f"{f + ' this':>18}{f + ' other':>18}{'ratio':>8}" for f in FIGURES))
    for v in args.variants.split(","):
        row = f"{v:<8}"
        for k in range(len(FIGURES)):
            a, b = best["this"][v][k], best["other"][v][k]
            row += f"{a:>18.0f}{b:>18.0f}{a / b:>8.3f}"
        print(row)


if __name__ == "__main__":
    main()
