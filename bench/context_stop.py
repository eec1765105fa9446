"""Does a trained driver stop for a context pedestrian standing in its lane? (issue 31)

    python bench/context_stop.py RUN_DIR [--episodes 20] [--gaps 8,15,25] [--speeds 3,6]

The test of issue 31's must-hold (tests/test_context_training.py) runs on a tiny run that
brakes everywhere; this asks a trained one. One pedestrian of the replayed crowd stands on
the lane centre ``gap`` m ahead of the vehicle's front bumper for the whole episode, the
run's own pedestrian already across (at its goal on the far pavement, so that the driver has
nobody else to yield to: a pedestrian still to cross makes it wait first); the vehicle starts at
``speed``. Per cell, over seeded episodes at the paper's midpoint population: the share in
which the vehicle hit the body (a counted context collision), the share in which it stopped
short of it (front bumper never past the body's near side), the closest the bumper came
(median, m; negative: past it) and the vehicle's speed there (median, m/s). Beside it, the
same episodes with the body left out: how far the driver gets when nothing stands there.
Every cell has room to stop at the driver's 5 m/s^2 (v^2 / 10 m) unless marked.
"""

from __future__ import annotations

import argparse

import numpy as np

from pedmujoco.envs.episode import run_episode
from pedmujoco.humans.params import Population
from pedmujoco.world.context import KIND_PED, ContextReplay
from pedmujoco.world.start_states import StartState
from training.loader import load_run

BODY_X, BODY_R = 5.0, 0.25  # m, the standing pedestrian's position on the lane centre, its radius
MAX_BRAKE = 5.0  # m/s^2, the driver's strongest braking
PED_ACROSS_Y = 6.0  # m, the run's own pedestrian on the far pavement: at its goal from the start


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def cell(pol: object, gap: float, speed: float, episodes: int, with_body: bool) -> dict[str, float]:
    """The shares and medians of one (gap, speed) cell over ``episodes`` seeded episodes."""
    cfg = pol.sim_config  # type: ignore[attr-defined]
    half = cfg.dims.veh_length / 2
    t_steps = cfg.max_steps + 1
    pos = np.tile(np.array([[[BODY_X, 0.0]]]), (t_steps, 1, 1))
    crowd = ContextReplay.make([KIND_PED], pos, cfg.dt, np.full((t_steps, 1), with_body))
    start = StartState(ped_x=-15.0, ped_y=PED_ACROSS_Y, ped_speed=0.0, ped_heading=0.0,
                       veh_x=BODY_X + BODY_R + half + gap, veh_speed=speed)
    hit, stopped, closest, speed_there = [], [], [], []
    for seed in range(episodes):
        tr = run_episode(pol, seed=seed, start_state=start, population=Population.midpoint(), config=cfg,
                         context=crowd)
        front = np.asarray(tr.states["veh_x"]) - half  # m, the front bumper per state
        gaps = front - (BODY_X + BODY_R)  # m to the body's near side (negative: past it)
        i = int(np.argmin(gaps))
        hit.append(bool(tr.outcome.get("context_collision", False)))
        stopped.append(bool(gaps.min() > 0.0))
        closest.append(float(gaps[i]))
        speed_there.append(float(np.asarray(tr.states["veh_speed"])[i]))
    return {"hit": float(np.mean(hit)), "stopped": float(np.mean(stopped)),
            "closest_m": float(np.median(closest)), "speed_mps": float(np.median(speed_there))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a training run folder (trained with --context-k K > 0 to see the body)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--gaps", default="8,15,25", help="m, bumper to the body at the start")
    ap.add_argument("--speeds", default="3,6", help="m/s, the vehicle's speed at the start")
    a = ap.parse_args()
    pol = load_run(a.run)
    k = pol.sim_config.context_k
    print(f"run {a.run}: variant {getattr(pol.variant, 'name', pol.variant)}, context_k {k} "
          f"({'observes' if k else 'does not observe'} the body), {a.episodes} episodes per cell")
    print(f"{'gap m':>6}{'v0 m/s':>8}{'hit':>6}{'stopped':>9}{'closest m':>11}{'speed there':>13}"
          f"{'| no body: min gap m':>22}{'speed there':>13}")
    for gap in _floats(a.gaps):
        for v in _floats(a.speeds):
            w = cell(pol, gap, v, a.episodes, True)
            o = cell(pol, gap, v, a.episodes, False)
            room = "" if v * v / (2 * MAX_BRAKE) < gap else "  (no room to stop)"
            print(f"{gap:>6.1f}{v:>8.1f}{w['hit']:>6.2f}{w['stopped']:>9.2f}{w['closest_m']:>11.2f}"
                  f"{w['speed_mps']:>13.2f}{o['closest_m']:>22.2f}{o['speed_mps']:>13.2f}{room}", flush=True)


if __name__ == "__main__":
    main()
