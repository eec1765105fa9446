"""Run one episode and keep it as a record (:class:`~pedmujoco.views.trace.EpisodeTrace`).

Rendering (``pedmujoco.views.render``) and rerun logging (``pedmujoco.views.record``) both draw
from an :class:`EpisodeTrace`, so a rollout is simulated once and every view of it
shows the same numbers. The env is stepped exactly as training steps it (a
:class:`pedmujoco.envs.policy.JointPolicy` acting on a batch of one), and the beliefs
are read from the simulator's arrays, the quantities the agents' observations
are built from.

Indexing: state arrays have ``n_steps + 1`` rows (row 0 = after reset, row k =
after step k); action and reward arrays have ``n_steps`` rows (row k = the
action taken in state k and the reward received on reaching state k + 1).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.humans.params import PARAM_NAMES, Population
from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.rewards import PED_TERMS, VEH_TERMS
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.views.trace import STATE_FIELDS, EpisodeTrace
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.start_states import StartState


def _snapshot(env: CrossingEnv) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    s = env.sim
    row = {
        "t": s.t[0], "ped_x": s.ped.x[0], "ped_y": s.ped.y[0], "ped_speed": s.gait.speed[0],
        "ped_heading": s.ped.heading[0], "gaze": s.ped.gaze[0], "veh_x": s.veh.x[0],
        "veh_y": s.veh.y[0], "veh_speed": s.veh.speed[0], "veh_accel": s.veh.accel[0],
        "veh_x_est": s.percept.veh_x_est[0], "veh_x_var": s.percept.veh_x_var[0],
        "veh_speed_est": s.percept.veh_speed_est[0], "veh_speed_var": s.percept.veh_speed_var[0],
    }
    return {k: float(v) for k, v in row.items()}, s.percept.ped_est[0].copy(), s.percept.ped_var[0].copy()


def run_episode(
    policy: JointPolicy,
    variant: str | Variant | None = None,
    seed: int | None = None,
    start_state: StartState | None = None,
    population: Population | None = None,
    config: SimConfig | None = None,
    context: ContextReplay | None = None,
) -> EpisodeTrace:
    """Roll out one episode of ``policy`` in a fresh ``CrossingEnv`` and record it.

    Args:
        policy: any JointPolicy; called on a batch of one, deterministically.
        variant: must match ``policy.variant`` (a policy trained for VC cannot drive
            an NC env: its observation vector has other features); ``None`` = the policy's.
        seed: seeds the episode's generator (population, parameters, start state, noise).
        start_state: fixes the start state (e.g. ``Pair.start_state()`` of a data set).
        population: fixes the population of non-policy parameters.
        config: simulation settings; its ``dt`` must equal ``policy.dt``.
        context: road users replayed around the agents (on the grid ``k * config.dt``). With
            ``config.context_k > 0`` the driver observes them as in training. With
            ``context_k = 0`` (a policy trained without context, e.g. the fitted DUT models)
            they are simulated, they collide with the vehicle and end the episode, but the
            driver does not observe them: the env runs with one context slot and the policy
            gets the driver's own features only (docs/views.md "Context road users").
    """
    v = get_variant(variant) if variant is not None else get_variant(policy.variant)
    pv = get_variant(policy.variant)
    if pv.name != v.name:
        raise ValueError(f"run_episode: variant {v.name!r} does not match the policy's {pv.name!r}")
    cfg = config or SimConfig()
    if not np.isclose(cfg.dt, policy.dt):
        raise ValueError(f"run_episode: config.dt = {cfg.dt} s but the policy acts at dt = {policy.dt} s")
    unobserved = context is not None and not cfg.context_k  # shown and colliding, not observed
    env = CrossingEnv(v, replace(cfg, context_k=1) if unobserved else cfg, population=population)
    opts: dict[str, object] = {"start_state": start_state} if start_state is not None else {}
    if context is not None:
        opts["context"] = context
    obs, infos = env.reset(seed=seed, options=opts or None)
    n_veh_obs = env.observation_space(VEH).shape[0]
    if unobserved:
        assert env.sim.context is not None
        n_veh_obs -= len(env.sim.context.features)  # the driver's own features come first
    draws = env.draws
    assert draws is not None  # set by reset()
    last_obs = dict(obs)
    rows, ests, vars_, steps = [], [], [], []
    ped_actions, veh_actions = [], []
    ped_terms: dict[str, list[float]] = {k: [] for k in PED_TERMS}
    veh_terms: dict[str, list[float]] = {k: [] for k in VEH_TERMS}
    truncated = False

    def snap() -> None:
        r, e, var = _snapshot(env)
        rows.append(r)
        steps.append(int(env.sim.steps[0]))
        ests.append(e)
        vars_.append(var)

    snap()
    while env.agents:
        a_ped, a_veh = policy.act(last_obs[PED][None], last_obs[VEH][None, :n_veh_obs],
                                  deterministic=True)
        a_ped = np.asarray(a_ped, float).reshape(1, -1)[0]
        a_veh = np.asarray(a_veh, float).reshape(1, -1)[0]
        actions = {PED: a_ped, VEH: a_veh}
        live = list(env.agents)
        obs, _rew, _term, trunc, infos = env.step({a: actions[a] for a in live})
        last_obs.update(obs)
        ped_actions.append(a_ped if PED in live else np.full_like(a_ped, np.nan))
        veh_actions.append(a_veh if VEH in live else np.full_like(a_veh, np.nan))
        for agent, store in ((PED, ped_terms), (VEH, veh_terms)):
            terms = infos.get(agent, {}).get("reward_terms", {})
            for k in store:
                store[k].append(float(terms.get(k, 0.0)))
        truncated = truncated or any(trunc.values())
        snap()

    s = env.sim
    states = {k: np.array([r[k] for r in rows]) for k in STATE_FIELDS}
    a_dim = env.action_space(PED).shape[0]
    outcome = {"collision": bool(s.collided[0]), "ped_at_goal": bool(s.ped.done[0] and not s.collided[0]),
               "veh_at_goal": bool(s.veh.done[0] and not s.collided[0]), "truncated": bool(truncated)}
    if s.context is not None and context is not None:
        outcome["context_collision"] = bool(s.context.collided[0])
    return EpisodeTrace(
        variant=v.name,
        dt=cfg.dt,
        seed=seed,
        start=draws.start,
        config=cfg,
        states=states,
        ped_est=np.array(ests),
        ped_var=np.array(vars_),
        ped_action=np.array(ped_actions).reshape(-1, a_dim),
        veh_action=np.array(veh_actions).reshape(-1, 1),
        ped_terms={k: np.array(x) for k, x in ped_terms.items()},
        veh_terms={k: np.array(x) for k, x in veh_terms.items()},
        params={p: float(s.episode_value(p)[0]) for p in PARAM_NAMES},
        population_mu={p: float(s.episode_value(f"mu_{p}")[0]) for p in PARAM_NAMES},
        population_sigma={p: float(s.episode_value(f"sigma_{p}")[0]) for p in PARAM_NAMES},
        outcome=outcome,
        context=None if context is None else context.at_steps(steps),
    )
