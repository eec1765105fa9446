"""Recovery with a trained SAC run (issue 6): simulate "real" data at a known population
with the run's policy from a data set's start states, fit it with a small budget through
``python -m fitting.fit``, and compare each fitted mean with the prior midpoint.

    python bench/fit_recovery.py --run RUN_DIR --data dut.csv [--iters 80] [--initial 20] \
        [--humans 4] [--objective nll,reverse] --out DIR

Prints, per objective and mean, the error as a share of the prior range, beside the
midpoint's error. Long (minutes per objective): a benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from data.canonical.load import Pair, load_set, make_set, write_set
from fitting.evaluation.rollout import full_segments, rollout
from pedmujoco.humans.params import PARAM_RANGES, Population
from training.loader import load_run

TRUTH = {"mu_nu_ped": 0.03, "sigma_nu_ped": 0.003, "mu_nu_veh": 0.08, "sigma_nu_veh": 0.005,
         "mu_w_ped": 0.15, "sigma_w_ped": 0.02, "mu_w_veh": 3.0, "sigma_w_veh": 0.3}


def simulate(run: Path, data: Path, humans: int, out_csv: Path) -> str:
    real = load_set(data)
    pol = load_run(run)
    variant = pol.variant.name
    pairs = []
    for rep in range(humans):  # several simulated "humans" per observed start
        r = rollout(pol, variant, Population.from_flat(TRUTH), full_segments(real), repeats=1,
                    seed=1000 + rep, data=real)
        st = r.states
        for i, p in enumerate(real.pairs):
            n = len(p)
            pairs.append(Pair(f"{p.pair_id}_s{rep}", "simulated", p.dt, p.site, p.t,
                              ped_x=st.ped_x[i, :n], ped_y=st.ped_y[i, :n],
                              ped_speed=st.ped_speed[i, :n], ped_heading=st.ped_heading[i, :n],
                              veh_x=st.veh_x[i, :n], veh_y=st.veh_y[i, :n],
                              veh_speed=st.veh_speed[i, :n], veh_heading=np.full(n, np.pi),
                              meta=dict(p.meta)))
    write_set(make_set(pairs, "simulated", real.dt, site=real.site), out_csv)
    return variant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--iters", default="80")
    ap.add_argument("--initial", default="20")
    ap.add_argument("--humans", type=int, default=4)
    ap.add_argument("--objective", default="nll,reverse")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    sim_csv = args.out / "simulated.csv"
    variant = simulate(args.run, args.data, args.humans, sim_csv)
    print(f"simulated {variant} data at {TRUTH} -> {sim_csv}")
    for kind in args.objective.split(","):
        out = args.out / f"fit_{kind}"
        subprocess.run([sys.executable, "-m", "fitting.fit", "--run", str(args.run), "--data",
                        str(sim_csv), "--iters", args.iters, "--initial", args.initial,
                        "--repeats", "2", "--seed", "5", "--objective", kind, "--no-progress",
                        "--out", str(out)], check=True)
        best = json.loads((out / "result.json").read_text())["best"]
        for k, true in TRUTH.items():
            if not k.startswith("mu_") or k not in best:
                continue
            lo, hi = PARAM_RANGES[k[3:]][0]
            err = abs(best[k] - true) / (hi - lo)
            mid = abs((lo + hi) / 2 - true) / (hi - lo)
            verdict = "better than midpoint" if err < mid else "NOT better than midpoint"
            print(f"{kind:8s} {k:10s} true {true:<7g} fitted {best[k]:<8.4g} "
                  f"err/range {err:.3f}  midpoint {mid:.3f}  {verdict}")


if __name__ == "__main__":
    main()
