"""Numbers behind docs/realism.md (issue 15's diagnosis): what the paper's reward pays for
speed, what the start states and the initial belief look like on a data set.

    python bench/realism_probe.py --data /tmp/dut.csv

Prints: (1) the pedestrian's reward for crossing a lane at a steady speed (time cost vs
walking effort at the paper's w_ped range); (2) the driver's arrival reward for covering
the distance at constant speed vs accelerating; (3) how far the 2 s segment starts lie
from the pairs' t = 0 states (KS per feature); (4) the pedestrian's initial position sd
over the data's segment starts for both readings of the initial belief (VMC). Pure
computation, no training; a few seconds.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.stats import ks_2samp

from data.canonical import load_set
from data.sim_config import sim_config_for
from data.splits import segments
from pedmujoco.params import PARAM_RANGES, Population
from pedmujoco.rewards import RewardConfig
from pedmujoco.sim import BatchSim, SimConfig, draw_episode
from pedmujoco.start_states import EmbeddedStartSampler
from pedmujoco.variants import get_variant
from pedmujoco.walking import leg_angle, step_duration, walking_effort


def pedestrian_reward(v: float, w_ped: float, width: float, r: RewardConfig) -> float:
    """Crossing ``width`` m straight at steady ``v`` (m/s): move + arrive - w_ped U per step."""
    t = width / v
    steps = t / float(step_duration(v))
    effort = w_ped * float(walking_effort(v, v, leg_angle(v))) * steps
    return width + r.arrive_base - r.arrive_time_cost * t - effort


def driver_reward(v0: float, dist: float, accel: float, v_max: float, r: RewardConfig) -> float:
    """Arrival reward after ``dist`` m from ``v0`` with constant ``accel`` up to ``v_max``."""
    if accel <= 0:
        return r.arrive_base - r.arrive_time_cost * dist / v0
    t_acc = (v_max - v0) / accel
    d_acc = v0 * t_acc + 0.5 * accel * t_acc**2
    if d_acc < dist:
        t = t_acc + (dist - d_acc) / v_max
    else:
        t = (-v0 + math.sqrt(v0**2 + 2 * accel * dist)) / accel
    return r.arrive_base - r.arrive_time_cost * t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    s = load_set(a.data)
    r = RewardConfig()
    # m: the median distance from a pair's first pedestrian position to the goal (y = W/2)
    width = float(np.median([s.site.lane_width / 2 - p.ped_y[0] for p in s.pairs]))
    print(f"(1) pedestrian, {width:.1f} m (median start to goal) at steady speed: reward "
          "(w_ped = low / mid / high of the range)")
    lo, hi = PARAM_RANGES["w_ped"][0]
    for v in (1.0, 1.4, 1.9, 2.4):
        vals = [pedestrian_reward(v, w, width, r) for w in (lo, 0.5 * (lo + hi), hi)]
        print(f"    v = {v:.1f} m/s: " + " / ".join(f"{x:.2f}" for x in vals))
    print("(2) driver from 1 m/s, 25 m to its goal: arrival reward")
    for acc, vmax in ((0.0, 1.0), (1.0, 2.0), (3.0, 9.0)):
        reward = driver_reward(1.0, 25.0, acc, vmax, r)
        print(f"    accel {acc:.0f} m/s^2 up to {vmax:.0f} m/s: {reward:.2f}")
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
        sd = np.sqrt(sim.veh_x_var)
        print(f"    {ib}: {np.median(sd):.3g} / {np.percentile(sd, 90):.3g}; "
              f"speed sd {cfg.veh_speed_belief_sd:.2f} m/s")


if __name__ == "__main__":
    main()
