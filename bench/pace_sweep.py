"""Do trained policies follow their parameters? (issue 27, deliverable 3)

    python bench/pace_sweep.py RUN_DIR [RUN_DIR ...] [--episodes 60] [--json out.json]

For each run: the pedestrian's free walking speed (fitting.measures.pace_probe: its crossing speed
on the road, no vehicle near)
at w_ped over the paper's range, and at c_time_ped over its range when the variant draws
it (VMC_time); the driver's peak acceleration with nothing to yield to, at the midpoint
and over c_comfort_veh when the variant draws it (VMC_comfort). Beside each figure, the
analytic optimum of the run's own objective (its gamma and time preference;
training.settings.optimal_pace) for the same crossing distance, and the undiscounted one; the return
the measured pace loses to the optimum; and, for an opt-in parameter, what a policy blind
to it gives up at its best fixed choice (the stake of following it). The other
parameters sit at the paper's midpoint. Stochastic episodes, seeded; about 10 s a point.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import numpy as np

from fitting.measures.pace_probe import free_acceleration, free_walking_speed, population_at
from pedmujoco.humans.params import PARAM_RANGES, Population
from pedmujoco.task.rewards import RewardConfig
from training.loader import load_run
from training.settings.optimal_pace import (
    driver_comfort_stake,
    driver_optimum,
    learner_return,
    pedestrian_optimum,
    pedestrian_rewards,
    pedestrian_time_stake,
)

BEHIND_KERB = 2.0  # m, fitting.measures.pace_probe's default start
VEH_X, VEH_SPEED = 20.0, 1.5  # m, m/s: free_acceleration's default start


def sweep(name: str, n: int = 5) -> list[float]:
    lo, hi = PARAM_RANGES[name][0]
    return [float(v) for v in np.linspace(lo, hi, n)]


def run_sweeps(run: str, episodes: int) -> dict[str, Any]:
    pol = load_run(run)
    cfg = pol.sim_config
    settings = pol.config["settings"]
    gamma, pref = float(settings["gamma"]), str(settings.get("time_preference", "discounted"))
    g = cfg.geometry
    width = g.lane_far_y - g.kerb_near_y  # m, kerb to goal: the crossing the probe's speed is of
    dist = VEH_X - (-g.crossing_width / 2 - cfg.dims.veh_length / 2)  # m, start to the vehicle's goal
    mid = Population.midpoint()
    out: dict[str, Any] = {"run": run, "variant": pol.variant.name, "gamma": gamma, "time_preference": pref,
                           "walk": [], "drive": []}
    params = ["w_ped"] + (["c_time_ped"] if "c_time_ped" in pol.variant.params else [])
    for p in params:
        for value in sweep(p):
            pop = population_at(p, value)
            kw = {"w_ped": pop.mu["w_ped"], "c_time": pop.mu.get("c_time_ped") if p == "c_time_ped" else None}
            r = free_walking_speed(pol, pop, n=episodes, behind_kerb=BEHIND_KERB)
            own = pedestrian_optimum(kw["w_ped"], width, gamma, pref, c_time=kw["c_time"])
            walked = (learner_return(*pedestrian_rewards(r.median, kw["w_ped"], width, RewardConfig(),
                                                         kw["c_time"]), gamma, pref)
                      if np.isfinite(r.median) and r.median > 0 else float("nan"))  # NaN: it never walked
            out["walk"].append({"param": p, "value": value, "speed": r.median, "q25": r.q25, "q75": r.q75,
                                "optimum": own.best, "regret": own.value - walked,
                                "optimum_undiscounted": pedestrian_optimum(kw["w_ped"], width, 1.0,
                                                                           "discounted",
                                                                           c_time=kw["c_time"]).best})
    mid_w = mid.mu["w_ped"]
    if "c_time_ped" in pol.variant.params:  # what following c_time is worth (docs/training.md)
        out["time_stake"] = dataclasses.asdict(pedestrian_time_stake(mid_w, width, gamma, pref,
                                                                     tuple(sweep("c_time_ped"))))
    comfort = "c_comfort_veh" in pol.variant.params
    if comfort:
        out["comfort_stake"] = dataclasses.asdict(driver_comfort_stake(
            VEH_SPEED, dist, cfg.extent.veh_speed_obs_max, gamma, pref, tuple(sweep("c_comfort_veh"))))
    for value in sweep("c_comfort_veh") if comfort else [0.0]:
        pop = population_at("c_comfort_veh", value) if comfort else mid
        r = free_acceleration(pol, pop, n=episodes, veh_x=VEH_X, veh_speed=VEH_SPEED)
        out["drive"].append({"param": "c_comfort_veh", "value": value, "peak_accel": r.median,
                             "q25": r.q25, "q75": r.q75,
                             "optimum": driver_optimum(VEH_SPEED, dist, cfg.extent.veh_speed_obs_max, gamma,
                                                       pref, c_comfort=value).best})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--episodes", type=int, default=60)
    ap.add_argument("--json", default=None, help="also write every figure to this file")
    a = ap.parse_args()
    results = []
    for run in a.runs:
        r = run_sweeps(run, a.episodes)
        results.append(r)
        print(f"{run}: {r['variant']}, gamma {r['gamma']}, {r['time_preference']}")
        print("  free crossing speed (m/s): param value -> median [q25, q75] | optimum own / undiscounted")
        for w in r["walk"]:
            print(f"    {w['param']} {w['value']:.3f} -> {w['speed']:.2f} [{w['q25']:.2f}, {w['q75']:.2f}]"
                  f" | {w['optimum']:.2f} / {w['optimum_undiscounted']:.2f}; return lost {w['regret']:.2f}")
        for key, what in (("time_stake", "c_time_ped"), ("comfort_stake", "c_comfort_veh")):
            if key in r:
                st = r[key]
                print(f"  ignoring {what} over its range costs at most {st['regret']:.2f} (best blind choice "
                      f"{st['blind_pace']:.2f}; the optimum's value spans {st['span']:.2f})")
        print("  driver's peak acceleration (m/s^2): c_comfort_veh -> median [q25, q75] | optimum own")
        for d in r["drive"]:
            print(f"    {d['value']:.3f} -> {d['peak_accel']:.2f} [{d['q25']:.2f}, {d['q75']:.2f}] | "
                  f"{d['optimum']:.2f}")
    if a.json:
        from pedmujoco.tools.atomic import atomic_write_text

        atomic_write_text(a.json, json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
