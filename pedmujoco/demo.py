"""``make demo``, first part: one episode of each variant with random actions.

Prints one line per variant: outcome, duration, and who crossed the crossing
point first (the pedestrian passing y = 0, the vehicle passing x = 0).
"""

from __future__ import annotations

import argparse

import numpy as np

from pedmujoco.envs.env import CrossingEnv
from pedmujoco.envs.policy import RandomPolicy
from pedmujoco.task.variants import PAPER_VARIANTS


def episode_summary(variant: str, seed: int) -> str:
    env = CrossingEnv(variant)
    env.reset(seed=seed)
    policy = RandomPolicy(variant, seed=seed)
    t_ped = t_veh = None
    info: dict = {}
    while env.agents:
        a_ped, a_veh = policy.act(np.zeros((1, 1)), np.zeros((1, 1)))
        _, _, _, trunc, info_step = env.step(
            {a: (a_ped[0] if a == "pedestrian" else a_veh[0]) for a in env.agents})
        info.update(info_step)
        s = env.sim
        if t_ped is None and s.ped.y[0] >= 0.0:
            t_ped = float(s.t[0])
        if t_veh is None and s.veh.x[0] <= 0.0:
            t_veh = float(s.t[0])
    any_info = next(iter(info.values()))
    if any_info["collision"]:
        outcome = "collision"
    elif any_info["ped_at_goal"] and any_info["veh_at_goal"]:
        outcome = "both at goal"
    else:
        outcome = "time limit"
    if t_ped is None and t_veh is None:
        first = "neither crossed"
    elif t_veh is None or (t_ped is not None and t_ped < t_veh):
        first = "pedestrian crossed first"
    else:
        first = "vehicle crossed first"
    return f"{variant:<4} {outcome:<13} {any_info['t']:5.1f} s  {first}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print("One episode per variant, random actions:")
    for v in PAPER_VARIANTS:
        print("  " + episode_summary(v, args.seed))


if __name__ == "__main__":
    main()
