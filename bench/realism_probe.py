"""Numbers behind docs/realism.md (issue 15's diagnosis): what the paper's reward pays for
speed, what the start states and the initial belief look like on a data set.

    python bench/realism_probe.py --data /tmp/dut.csv

Prints: (1) the pedestrian's return for crossing a lane at a steady speed (time cost vs
walking effort at the paper's w_ped range) and its optimal speed, undiscounted, at the
discounts of the presets and at the run's own objective (``--run``, or ``--gamma`` and
``--time-preference``: training.settings.time_preference); (2) the same for the driver covering the
distance at constant speed vs accelerating, with the optimal acceleration; (3) how far
the 2 s segment starts lie from the pairs' t = 0 states (KS per feature); (4) the
pedestrian's initial position sd over the data's segment starts for both readings of the
initial belief (VMC). Pure
computation, no training; a few seconds.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import ks_2samp

from data.canonical.load import load_set
from data.derived.pair_sim import sim_config_for
from data.derived.splits import segments
from pedmujoco.humans.params import PARAM_RANGES, Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.rewards import RewardConfig
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler
from training.runfolder.run_dir import read_run_config
from training.settings.config import TrainConfig
from training.settings.optimal_pace import (
    driver_optimum,
    driver_rewards,
    learner_return,
    pedestrian_optimum,
    pedestrian_rewards,
)

SPEEDS = (1.0, 1.2, 1.4, 1.6, 1.9, 2.2, 2.4)  # m/s


def pedestrian_table(width: float, r: RewardConfig, gamma: float, preference: str) -> None:
    """Learner returns at the steady speeds for w_ped at the low / mid / high of its range."""
    lo, hi = PARAM_RANGES["w_ped"][0]
    ws = (lo, 0.5 * (lo + hi), hi)
    for v in SPEEDS:
        vals = [learner_return(*pedestrian_rewards(v, w, width, r), gamma, preference) for w in ws]
        print(f"    v = {v:.1f} m/s: " + " / ".join(f"{x:6.2f}" for x in vals))
    best = [pedestrian_optimum(w, width, gamma, preference, r) for w in ws]
    print("    optimum (0.05 m/s grid): " + " / ".join(f"{o.best:.2f} m/s" for o in best))


def driver_table(v0: float, dist: float, r: RewardConfig, gamma: float, preference: str) -> None:
    """Learner returns of constant speed against accelerating, and the optimal acceleration
    without and with the comfort cost at the break-even of docs/realism.md (0.44)."""
    for acc, vmax in ((0.0, v0), (1.0, 2.0), (3.0, 9.0)):
        ret = learner_return(*driver_rewards(v0, dist, acc, vmax, r), gamma, preference)
        print(f"    accel {acc:.0f} m/s^2 up to {vmax:.0f} m/s: {ret:6.2f}")
    for c in (0.0, 0.25, 0.44):
        o = driver_optimum(v0, dist, 9.0, gamma, preference, r, c_comfort=c)
        print(f"    optimal accel up to 9 m/s with comfort {c:.2f}: {o.best:.2f} m/s^2 ({o.value:.2f})")


def objectives(gamma: float, preference: str) -> list[tuple[str, float, str]]:
    """(label, gamma, preference) rows: undiscounted, the paper's and the fast preset's
    discounts, and the run's own objective."""
    rows = [("undiscounted (gamma 1)", 1.0, "discounted"), ("gamma 0.999", 0.999, "discounted"),
            ("gamma 0.995 (paper)", 0.995, "discounted"), ("gamma 0.99 (fast, before issue 27)", 0.99,
                                                            "discounted")]
    own = (f"the run's: gamma {gamma}, {preference}", gamma, preference)
    if (gamma, preference) not in [(g, p) for _, g, p in rows]:
        rows.append(own)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--run", default=None, help="a training run: its gamma and time preference "
                    "(default: --gamma and --time-preference)")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--time-preference", default="discounted")
    a = ap.parse_args()
    gamma, pref = a.gamma, a.time_preference
    if a.run:
        cfg = TrainConfig.from_dict(read_run_config(a.run)["settings"], where=a.run)
        gamma, pref = cfg.gamma, cfg.time_preference
    s = load_set(a.data)
    r = RewardConfig()
    # m: the median distance from a pair's first pedestrian position to the goal (y = W/2)
    width = float(np.median([s.site.lane_width / 2 - p.ped_y[0] for p in s.pairs]))
    print(f"(1) pedestrian, {width:.1f} m (median start to goal) at steady speed: learner return "
          "(w_ped = low / mid / high of the range)")
    for label, g, p in objectives(gamma, pref):
        print(f"  {label}")
        pedestrian_table(width, r, g, p)
    print("(2) driver from 1.5 m/s, 25 m to its goal: learner return (arrival, comfort)")
    for label, g, p in objectives(gamma, pref):
        print(f"  {label}")
        driver_table(1.5, 25.0, r, g, p)
    segs = segments(s, 2.0)
    n0 = sum(g.start == 0 for g in segs)
    print(f"(3) {len(segs)} segment starts, {n0} at t = 0: KS (t = 0 vs later starts)")
    for f in ("veh_speed", "veh_x", "ped_y", "ped_speed"):
        first = [getattr(g.start_state(), f) for g in segs if g.start == 0]
        later = [getattr(g.start_state(), f) for g in segs if g.start > 0]
        print(f"    {f}: KS {ks_2samp(first, later).statistic:.2f}, median {np.median(first):.2f} -> "
              f"{np.median(later):.2f}")
    print("(4) VMC pedestrian's initial sd of the vehicle's x over the segment starts (m), median / p90")
    for ib in ("paper", "fixation"):
        cfg = sim_config_for(s, float(s.dt), 20, SimConfig(initial_belief=ib))
        sim = BatchSim(len(segs), get_variant("VMC"), cfg)
        for i, g in enumerate(segs):
            sim.reset_one(i, draw_episode(np.random.default_rng(i), EmbeddedStartSampler(), cfg.max_steps,
                                          population=Population.midpoint(), start=g.start_state()))
        sd = np.sqrt(sim.percept.veh_x_var)
        print(f"    {ib}: {np.median(sd):.3g} / {np.percentile(sd, 90):.3g}; "
              f"speed sd {cfg.veh_speed_belief_sd:.2f} m/s")


if __name__ == "__main__":
    main()
