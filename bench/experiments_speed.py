"""Time of each crossing experiment's default grid on one run, on one core (issue 28).

    .venv/bin/python bench/experiments_speed.py [--run models/cqut/VMC] [--episodes 100]

Target: each experiment under 2 min on one core (numpy, OpenBLAS and torch held to one
thread). The default grids: gap acceptance 3 speeds x 13 gaps, encounter 13 times to arrival,
``fitting.experiments.grid.EPISODES`` episodes per cell, the pedestrian standing 0.3 m behind
the kerb.

The run is simulated in the ``leeds`` extent, not its own: the committed runs were trained in
the 30 m default extent, which refuses most of the grid (a vehicle 7 s x 25 mph = 78 m out),
and the leeds regime is the one the experiments are for. The policy's behaviour there is not
the run's (its observations are scaled to the longer road), so read the times, not the
curves; the cost of a step (the nets, the simulator) is the run's. The leeds extent holds
both default grids (none refused since its approach is 115 m); a refused cell would be
counted, not simulated.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # one core, before numpy is imported

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from fitting.experiments.grid import EPISODES  # noqa: E402
from fitting.experiments.run import EXPERIMENTS  # noqa: E402
from pedmujoco.world.extent import EXTENT_PRESETS  # noqa: E402
from training.loader import load_run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", default=str(ROOT / "models" / "cqut" / "VMC"))
    ap.add_argument("--episodes", type=int, default=EPISODES)
    ap.add_argument("--extent", default="leeds", choices=sorted(EXTENT_PRESETS))
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_run(args.run)
    e = EXTENT_PRESETS[args.extent]
    cfg = dataclasses.replace(policy.sim_config, extent=e, max_time=e.time_limit)
    print(f"run {args.run} ({policy.variant.name}), simulated in the {args.extent} extent, "
          f"{args.episodes} episodes per cell, 1 thread")
    for name, fn in EXPERIMENTS.items():
        wall, cpu = time.perf_counter(), time.process_time()
        table = fn(policy, cfg, episodes=args.episodes, seed=0)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        n = len(table["rows"]) * args.episodes
        print(f"{name:15s} {len(table['rows']):3d} cells ({len(table['refused'])} refused), {n:5d} episodes: "
              f"{wall:6.1f} s wall, {cpu:6.1f} s CPU (target < 120 s)")


if __name__ == "__main__":
    main()
