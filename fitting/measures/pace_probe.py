"""What pace a trained policy chooses when nothing hurries it (issue 27, deliverable 3).

Why: the optimum of the reward (training.settings.optimal_pace) is only what a converged policy
*should* do; whether the policy follows its non-policy parameters has to be measured.
Two probes, each a batch of seeded stochastic episodes at a population whose parameter
under test is fixed (sigma 0) and the others at the paper's midpoint:

- ``free_walking_speed``: the pedestrian starts ``behind_kerb`` m behind the near kerb on
  the zebra's centre line, walking straight across at 1.3 m/s; the vehicle starts at the
  far end of the run's approach at the extent's slowest speed and brakes at the action
  limit (it stands about 28 m away in the default extent): no vehicle near. The speed is
  the pedestrian's crossing speed, its path length on the road over its time on the road
  (from the kerb to its goal), from its positions; over episodes the median. Not the
  speed over the whole walk: the trained pedestrians nearly stop in an episode's first
  seconds (looking at the vehicle), and the steps of that stop would make a walking-speed
  median measure the stop, not the pace.
- ``free_acceleration``: the vehicle starts ``veh_x`` m upstream at ``veh_speed`` m/s and
  the pedestrian stands on the near pavement 3 m behind the kerb, 15 m past the crossing
  point on the vehicle's exit side (never on the road): nothing to yield to. The figure is
  the vehicle's peak actual (low-passed) acceleration before its goal, median over episodes.

The partner the probe holds (the braking vehicle, the standing pedestrian) is scripted
here; the other agent acts from the trained policy, sampled, as in the paper's rollouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

PED_START_SPEED = 1.3  # m/s


@dataclass(frozen=True)
class PaceResult:
    median: float
    """The probe's figure: m/s (walking speed) or m/s^2 (peak acceleration)."""
    q25: float
    q75: float
    per_episode: tuple[float, ...]
    """The figure of each episode (NaN where the agent never walked / drove)."""


def population_at(name: str, value: float) -> Population:
    """The paper's midpoint population with parameter ``name`` fixed at ``value`` (sigma 0)."""
    mid = Population.midpoint()
    return Population(mu={**mid.mu, name: float(value)}, sigma={**mid.sigma, name: 0.0})


def _rollout(policy: JointPolicy, cfg: SimConfig, pop: Population, start: StartState, n: int,
             seed: int, hold: str) -> dict[str, np.ndarray]:
    """n seeded episodes from ``start``; ``hold`` ('veh', 'ped' or 'none') is the scripted side.
    Returns (n, T) arrays of the states the probes read."""
    sim = BatchSim(n, get_variant(policy.variant), cfg)
    sampler = EmbeddedStartSampler(cfg.geometry, extent=cfg.extent)
    for i in range(n):
        sim.reset_one(i, draw_episode(np.random.default_rng([seed, i]), sampler, cfg.max_steps, pop, start))
    names = ("ped_x", "ped_y", "veh_accel", "ped_live", "veh_live")
    rows: dict[str, list[np.ndarray]] = {k: [] for k in names}
    torch.manual_seed(seed)
    while not sim.ended.all():
        for k, live in (("ped_live", ~sim.ended & ~sim.ped.done), ("veh_live", ~sim.ended & ~sim.veh.done)):
            rows[k].append(live)
        rows["ped_x"].append(sim.ped.x.copy())
        rows["ped_y"].append(sim.ped.y.copy())
        o_ped, o_veh = sim.observe()
        a_ped, a_veh = policy.act(o_ped, o_veh, deterministic=False)
        if hold == "veh":
            a_veh = np.full_like(a_veh, cfg.veh_accel_min)
        elif hold == "ped":
            a_ped = np.zeros_like(a_ped)
        sim.step(a_ped, a_veh)
        rows["veh_accel"].append(sim.veh.accel.copy())
    rows["ped_x"].append(sim.ped.x.copy())
    rows["ped_y"].append(sim.ped.y.copy())
    return {k: np.stack(v, axis=1) for k, v in rows.items()}


def _summary(per: np.ndarray) -> PaceResult:
    ok = per[np.isfinite(per)]
    if not len(ok):
        return PaceResult(float("nan"), float("nan"), float("nan"), tuple(per.tolist()))
    q25, med, q75 = np.percentile(ok, [25, 50, 75])
    return PaceResult(float(med), float(q25), float(q75), tuple(per.tolist()))


def free_walking_speed(policy: JointPolicy, pop: Population, n: int = 60, seed: int = 0,
                       behind_kerb: float = 2.0, config: SimConfig | None = None) -> PaceResult:
    """The pedestrian's crossing speed with no vehicle near (module doc), m/s."""
    cfg = config or policy.sim_config  # type: ignore[attr-defined]
    g, e = cfg.geometry, cfg.extent
    start = StartState(ped_x=0.0, ped_y=g.kerb_near_y - behind_kerb, ped_speed=PED_START_SPEED,
                       ped_heading=0.0, veh_x=e.approach_length, veh_speed=e.veh_speed_min)
    r = _rollout(policy, cfg, pop, start, n, seed, hold="veh")
    return _summary(crossing_speeds(r["ped_x"], r["ped_y"], r["ped_live"], g.kerb_near_y, g.lane_far_y,
                                    cfg.dt))


def crossing_speeds(x: np.ndarray, y: np.ndarray, live: np.ndarray, kerb_y: float, goal_y: float,
                    dt: float) -> np.ndarray:
    """(n,) path length on the road over the time on it, m/s: from the first step that
    starts at or past the kerb (y >= ``kerb_y``) to the goal (y >= ``goal_y``). NaN for an
    episode that never stepped onto the road or never arrived. ``x``, ``y``: (n, T + 1) positions; ``live``:
    (n, T) the pedestrian was live during step t."""
    out = np.full(len(x), np.nan)
    for i in range(len(x)):
        on_road = np.flatnonzero(live[i] & (y[i, :-1] >= kerb_y))
        if not len(on_road) or y[i].max() < goal_y:
            continue
        a, b = int(on_road[0]), int(np.flatnonzero(live[i])[-1]) + 1  # steps a .. b-1
        path = np.hypot(np.diff(x[i, a:b + 1]), np.diff(y[i, a:b + 1])).sum()
        out[i] = path / ((b - a) * dt)
    return out


def free_acceleration(policy: JointPolicy, pop: Population, n: int = 60, seed: int = 0,
                      veh_x: float = 20.0, veh_speed: float = 1.5, config: SimConfig | None = None
                      ) -> PaceResult:
    """The vehicle's peak acceleration with nothing to yield to (module doc), m/s^2."""
    cfg = config or policy.sim_config  # type: ignore[attr-defined]
    g = cfg.geometry
    start = StartState(ped_x=-15.0, ped_y=g.kerb_near_y - 3.0, ped_speed=0.0, ped_heading=0.0,
                       veh_x=veh_x, veh_speed=veh_speed)
    r = _rollout(policy, cfg, pop, start, n, seed, hold="ped")
    acc = np.where(r["veh_live"], r["veh_accel"], -np.inf)
    per = acc.max(axis=1)
    return _summary(np.where(np.isfinite(per), per, np.nan))

