"""The batched rollout evaluator reproduces single CrossingEnv episodes, starts from the
observed state, and rejects inconsistent inputs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import META, synthetic_pair

from data.canonical.load import Pair, make_set
from data.derived.pair_sim import sim_config_for
from fitting.evaluation.objective import Objective
from fitting.evaluation.rollout import full_segments, rollout, split_segments
from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.envs.policy import ConstantPolicy
from pedmujoco.humans.params import Population
from pedmujoco.task.variants import get_variant
from pedmujoco.world.geometry import SiteGeometry

DT = 0.1  # s


def _pair(pid: str, ped_x0: float, veh_x0: float, veh_v: float, veh_a: float = 0.0,
          n: int = 61, dt: float = DT) -> Pair:
    """Pedestrian walking straight across at 1.2 m/s from y = -4; vehicle approaching
    at constant acceleration ``veh_a`` (m/s^2, speed floored at 0)."""
    return synthetic_pair(pid, n, dt, veh_x0, veh_v, veh_a, ped_x0, -4.0, 1.2, meta=META)


def _set(dt: float = DT):
    pairs = [_pair("a", 0.5, 25.0, 8.0, -1.0, dt=dt), _pair("b", -1.0, 12.0, 5.0, 0.5, dt=dt),
             _pair("c", 2.0, 20.0, 10.0, -2.0, dt=dt)]
    return make_set(pairs, "synthetic", dt)


class ObsPolicy:
    """Deterministic, observation-dependent actions: any difference in what an agent
    perceives (noise, beliefs) changes its action, so equal trajectories mean equal
    perception."""

    def __init__(self, variant: str) -> None:
        self.variant = get_variant(variant)
        self.dt = DT
        env = CrossingEnv(self.variant)
        k_ped = env.observation_space(PED).shape[0]
        k_veh = env.observation_space(VEH).shape[0]
        self.a_ped = env.action_space(PED).shape[0]
        g = np.random.default_rng(7)
        self.w_ped = g.normal(0, 1, (k_ped, self.a_ped))
        self.w_veh = g.normal(0, 1, (k_veh, 1))

    def act(self, obs_ped, obs_veh, deterministic=True):
        z = np.tanh(obs_ped @ self.w_ped - 0.5 * self.w_ped.sum(0))
        ped = np.empty((len(obs_ped), self.a_ped))
        ped[:, 0] = 1.3 + z[:, 0]  # m/s
        ped[:, 1] = 0.2 * z[:, 1]  # rad
        if self.a_ped > 2:
            ped[:, 2] = 1.2 * z[:, 2]  # rad
        veh = 3.0 * np.tanh(obs_veh @ self.w_veh - 0.5 * self.w_veh.sum(0)) - 1.0  # m/s^2
        return ped, veh


def _single_episode(policy, variant, pop, seg, seed, cfg):
    """The plain loop: one CrossingEnv episode; returns (steps+1, 10) env states."""
    env = CrossingEnv(variant, config=cfg, population=pop)
    obs, _ = env.reset(seed=int(seed), options={"start_state": seg.start_state(), "population": pop})
    states = [env.state()]
    for _ in range(seg.n_steps):
        if not env.agents:
            break
        a_ped, a_veh = policy.act(obs[PED][None], obs[VEH][None])
        acts = {PED: a_ped[0], VEH: a_veh[0]}
        new_obs, *_ = env.step({a: acts[a] for a in env.agents})
        obs = {**obs, **new_obs}  # a finished agent keeps its last observation (unused: the
        # policy's actions for one agent depend only on that agent's observation)
        states.append(env.state())
    return np.array(states)


@pytest.mark.parametrize("variant", ["NC", "VMC"])
def test_batch_equals_single_crossingenv_episodes(variant: str) -> None:
    data = _set()
    segs = full_segments(data)
    pop = Population.midpoint()
    policy = ObsPolicy(variant)
    r = rollout(policy, variant, pop, segs, repeats=3, seed=11, data=data, deterministic=True,
                continue_after_goal=False)
    cfg = sim_config_for(data, DT, max(s.n_steps for s in segs))
    n_cmp = 0
    for m in range(r.n):
        ref = _single_episode(policy, variant, pop, segs[r.segment[m]], r.seeds[m], cfg)
        k = len(ref)
        np.testing.assert_allclose(r.states.ped_x[m, :k], ref[:, 0], atol=1e-9)
        np.testing.assert_allclose(r.states.ped_y[m, :k], ref[:, 1], atol=1e-9)
        np.testing.assert_allclose(r.states.ped_speed[m, :k], ref[:, 2], atol=1e-9)
        np.testing.assert_allclose(r.states.ped_heading[m, :k], ref[:, 3], atol=1e-9)
        np.testing.assert_allclose(r.gaze[m, :k], ref[:, 4], atol=1e-9)
        np.testing.assert_allclose(r.states.veh_x[m, :k], ref[:, 5], atol=1e-9)
        np.testing.assert_allclose(r.states.veh_speed[m, :k], ref[:, 7], atol=1e-9)
        np.testing.assert_allclose(r.veh_accel_sim[m, :k], ref[:, 8], atol=1e-9)
        n_cmp += k
    assert n_cmp > r.n * 10  # the episodes ran, not just their start states
    repeats_differ = np.ptp(r.states.ped_x.reshape(len(segs), 3, -1), axis=1).max()
    if variant == "NC":
        assert repeats_differ < 1e-12  # no perceptual noise: a deterministic policy repeats exactly
    else:
        assert repeats_differ > 1e-3  # the noise differs between seeds and changes behaviour


def test_rollout_starts_from_the_observed_state() -> None:
    data = _set()
    segs = split_segments(data, 2.0)
    assert len(segs) == 9  # three 6 s pairs -> three 2 s segments each
    r = rollout(ConstantPolicy("MC", veh_accel=0.0), "MC", Population.midpoint(), segs, repeats=2,
                seed=0, data=data)
    real = r.real_states()
    rows = r.segment
    for f in ("ped_x", "ped_y", "ped_speed", "ped_heading", "veh_x", "veh_speed"):
        np.testing.assert_allclose(getattr(r.states, f)[:, 0], getattr(real, f)[rows, 0], atol=1e-12)
    # The vehicle starts with the data's acceleration (pair "a" brakes at -1 m/s^2) and
    # the low-pass then moves it towards the policy's 0 target.
    a0 = np.array([s.start_state().veh_accel for s in segs])[rows]
    first = r.segment == 0
    assert a0[first][0] == pytest.approx(-1.0, abs=1e-6)
    assert np.all(r.veh_accel_sim[first, 1] < 0) and np.all(r.veh_accel_sim[first, 1] > -1.0)


def test_finished_pedestrian_keeps_walking_at_its_last_velocity() -> None:
    data = make_set([_pair("far", 0.0, 25.0, 1.0)], "synthetic", DT)
    segs = full_segments(data)
    r = rollout(ConstantPolicy("NC", ped_speed=2.0, veh_accel=0.0), "NC", Population.midpoint(),
                segs, repeats=1, seed=0, data=data)
    live = r.ped_live[0]
    assert not live.all()  # it reached the far lane edge within 6 s
    k = int(np.argmin(live))
    y = r.states.ped_y[0]
    np.testing.assert_allclose(np.diff(y[k - 1:]), 2.0 * DT, atol=1e-9)  # 2 m/s straight across
    assert y[-1] > SiteGeometry().lane_far_y + 1.0


def test_dt_mismatch_is_rejected_with_the_pair_named() -> None:
    data = _set(dt=0.2)
    with pytest.raises(ValueError, match=r"pair a: dt 0.2 s differs .* 0.1 s"):
        rollout(ConstantPolicy("NC"), "NC", Population.midpoint(), full_segments(data), data=data)
    with pytest.raises(ValueError, match="dt"):
        Objective(ConstantPolicy("NC"), data)


def test_variant_mismatch_is_rejected() -> None:
    data = _set()
    with pytest.raises(ValueError, match="variant 'NC'.*'VMC'"):
        rollout(ConstantPolicy("NC"), "VMC", Population.midpoint(), full_segments(data), data=data)


def test_objective_prefers_the_policy_closer_to_the_data() -> None:
    # The real pedestrians walk at 1.2 m/s: a 1.2 m/s policy must score a lower
    # composite NLL than a 2.4 m/s one, and repeated calls are reproducible.
    data = _set()
    pop = Population.midpoint()
    near = Objective(ConstantPolicy("VMC", ped_speed=1.2), data, repeats=2)
    far = Objective(ConstantPolicy("VMC", ped_speed=2.4), data, repeats=2)
    assert near(pop) < far(pop)
    assert near(pop) == near(pop) == near(pop.to_flat())  # reproducible; flat dicts accepted


class _TorchSampledPolicy:
    """Samples its speed from torch's global generator, as SB3's SAC actors do."""

    variant = get_variant("NC")
    dt = DT

    def act(self, obs_ped, obs_veh, deterministic=True):  # type: ignore[no-untyped-def]
        import torch

        n = len(obs_ped)
        speed = 1.0 + 0.5 * torch.rand(n).numpy()
        return np.stack([speed, np.zeros(n)], 1), np.zeros((n, 1))


def test_stochastic_policy_rollouts_repeat_and_leave_torch_state_alone() -> None:
    import torch

    data = _set()
    segs = split_segments(data, 2.0)
    pol = _TorchSampledPolicy()
    torch.manual_seed(123)
    before = torch.get_rng_state()
    a = rollout(pol, "NC", Population.midpoint(), segs, repeats=2, seed=5, data=data)
    b = rollout(pol, "NC", Population.midpoint(), segs, repeats=2, seed=5, data=data)
    c = rollout(pol, "NC", Population.midpoint(), segs, repeats=2, seed=6, data=data)
    np.testing.assert_array_equal(a.states.ped_y, b.states.ped_y)
    assert not np.array_equal(np.nan_to_num(a.states.ped_y), np.nan_to_num(c.states.ped_y))
    assert torch.equal(torch.get_rng_state(), before)


def test_segments_of_a_pair_share_the_individual_of_each_repeat(monkeypatch: pytest.MonkeyPatch) -> None:
    """Paper, fitting: the three 2 s segments of a 6 s pair use shared non-policy parameter
    values. Per (pair, repeat) every segment gets the same drawn individual; other repeats
    and other pairs draw their own; each segment keeps its own observation noise."""
    import fitting.evaluation.rollout as rollout_module

    seen: list = []
    orig = rollout_module.reset_many

    def spy(sim, idx, draws):  # type: ignore[no-untyped-def]
        seen.extend(draws)  # the episodes' draws, in episode order (idx = 0..m-1)
        return orig(sim, idx, draws)

    monkeypatch.setattr(rollout_module, "reset_many", spy)
    data = _set()
    segs = split_segments(data, 2.0)
    assert len(segs) == 9  # three pairs of 6 s, three segments each
    repeats = 4
    pop = Population.midpoint()  # sigmas > 0: individuals differ from draw to draw
    rollout(ConstantPolicy(get_variant("VMC")), "VMC", pop, segs, repeats=repeats, seed=3, data=data)
    assert len(seen) == len(segs) * repeats
    by_key: dict = {}
    for m, d in enumerate(seen):
        seg = segs[m // repeats]
        by_key.setdefault((seg.pair_id, m % repeats), []).append(d)
    for draws in by_key.values():
        assert len(draws) == 3
        assert all(d.individual == draws[0].individual for d in draws)
        assert not np.array_equal(draws[0].noise_z, draws[1].noise_z)
    firsts = [v[0].individual["w_ped"] for v in by_key.values()]
    assert len(set(firsts)) == len(firsts)  # every (pair, repeat) has its own individual


def test_after_its_last_live_sample_an_agent_moves_on_at_its_last_velocity() -> None:
    """``continue_at_constant_velocity``: the samples after an agent left (and not frozen)
    continue along its last heading at its last speed; live and frozen samples are kept."""
    from fitting.evaluation.continuation import continue_at_constant_velocity

    g = np.random.default_rng(0)
    m, t, dt = 40, 21, 0.1
    x, y, sp, hd = (g.normal(0, 5, (m, t)) for _ in range(4))
    end = g.integers(1, t + 3, m)
    live = np.arange(t)[None, :] < end[:, None]
    frozen = g.random((m, t)) < 0.1
    before = [v.copy() for v in (x, y, sp, hd)]
    continue_at_constant_velocity(x, y, sp, hd, live, frozen, dt)
    done = ~live & ~frozen
    for v, v0 in zip((x, y, sp, hd), before, strict=True):
        assert np.array_equal(v[~done], v0[~done])
    for r in np.nonzero(done.any(axis=1))[0]:
        k0 = max(int(end[r]) - 1, 0)
        ks = np.nonzero(done[r])[0]
        tau = (ks - k0) * dt
        s0, h0 = before[2][r, k0], before[3][r, k0]
        np.testing.assert_allclose(x[r, ks], before[0][r, k0] + s0 * np.sin(h0) * tau, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y[r, ks], before[1][r, k0] + s0 * np.cos(h0) * tau, rtol=0, atol=1e-12)
        assert np.all(sp[r, ks] == s0) and np.all(hd[r, ks] == h0)
    vx = g.normal(0, 5, (m, t))  # the vehicle (no heading): along -x
    v0 = vx.copy()
    continue_at_constant_velocity(vx, None, sp, None, live, frozen, dt)  # type: ignore[arg-type]
    r = int(np.nonzero(done.any(axis=1))[0][0])
    k0, ks = max(int(end[r]) - 1, 0), np.nonzero(done[r])[0]
    np.testing.assert_allclose(vx[r, ks], v0[r, k0] - sp[r, k0] * (ks - k0) * dt, atol=1e-12)
