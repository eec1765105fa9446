"""Batched simulator core: N independent crossing episodes stepped in lockstep.

``CrossingEnv`` is this core with N = 1, and the batched rollout evaluator is the
same core with N = rollouts, so both give the same trajectories by construction.
All randomness of an episode is drawn at reset, from that episode's own
generator, by :func:`draw_episode` (population, individual parameters, start
state, initial-belief and observation noise), so stepping draws nothing.

``step()`` is a fixed pipeline: actuate -> move -> collide -> perceive -> reward ->
terminate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from pedmujoco import zones
from pedmujoco.driver import integrate_vehicle, lowpass_accel
from pedmujoco.geometry import SiteGeometry
from pedmujoco.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.params import PARAM_NAMES, Population
from pedmujoco.perception import BatchKalman
from pedmujoco.rewards import RewardConfig, pedestrian_terms, total, vehicle_terms
from pedmujoco.scene import AgentDims, CrossingScene
from pedmujoco.start_states import StartSampler, StartState
from pedmujoco.variants import Variant
from pedmujoco.vision import (
    DRIVER_EYE_HEIGHT,
    PED_EYE_HEIGHT,
    acuity_noise_factor,
    eccentricity_deg,
    position_noise_sd,
)
from pedmujoco.walking import BallisticGait

_MIN_SD = 1e-3  # m, floor on the observation noise so the Kalman update stays regular


@dataclass(frozen=True)
class SimConfig:
    """Everything the paper or DESIGN.md fixes about the simulation, one place."""

    dt: float = 0.1  # s, control step
    max_time: float = 20.0  # s, truncation
    ped_speed_max: float = 2.5  # m/s
    ped_turn_max: float = math.radians(30)  # rad per decision
    gaze_max: float = math.radians(90)  # rad, relative to the body
    veh_accel_min: float = -5.0  # m/s^2
    veh_accel_max: float = 3.0  # m/s^2
    ped_speed_belief_sd: float = 0.3  # m/s, initial belief sd of the pedestrian's speed
    veh_speed_belief_sd: float = 1.5  # m/s, initial belief sd of the vehicle's speed
    ped_accel_sd: float = 1.0  # m/s^2, Kalman process noise for a pedestrian target
    veh_accel_sd: float = 2.0  # m/s^2, Kalman process noise for a vehicle target
    geometry: SiteGeometry = field(default_factory=SiteGeometry)
    dims: AgentDims = field(default_factory=AgentDims)
    reward: RewardConfig = field(default_factory=RewardConfig)

    @property
    def max_steps(self) -> int:
        return int(round(self.max_time / self.dt))


class EpisodeDraws(NamedTuple):
    """Every random number of one episode, drawn at reset."""

    population: Population
    individual: dict[str, float]  # nu_ped, w_ped (pedestrian); nu_veh, w_veh (vehicle)
    start: StartState
    belief_z: np.ndarray  # (6,) standard normals for the initial beliefs
    noise_z: np.ndarray  # (max_steps + 1, 3): ped sees veh x; veh sees ped x, y


def draw_episode(
    rng: np.random.Generator,
    sampler: StartSampler,
    n_steps: int,
    population: Population | None = None,
    start: StartState | None = None,
) -> EpisodeDraws:
    """Draw one episode in a fixed order from its generator (seeding contract)."""
    pop = population if population is not None else Population.sample(rng)
    indiv = pop.draw_individual(rng)
    st = start if start is not None else sampler.sample(rng)
    belief_z = rng.standard_normal(6)
    noise_z = rng.standard_normal((n_steps + 1, 3))
    return EpisodeDraws(pop, indiv, st, belief_z, noise_z)


class StepInfo(NamedTuple):
    ped_reward: np.ndarray
    veh_reward: np.ndarray
    ped_terms: dict[str, np.ndarray]
    veh_terms: dict[str, np.ndarray]
    ped_done: np.ndarray  # the pedestrian left this step (goal or episode end)
    veh_done: np.ndarray
    collided: np.ndarray
    truncated: np.ndarray
    ended: np.ndarray


class BatchSim:
    """State of N episodes as arrays of shape (N,); one variant for the whole batch."""

    def __init__(self, n: int, variant: Variant, config: SimConfig | None = None,
                 scene: CrossingScene | None = None) -> None:
        self.n = n
        self.variant = variant
        self.cfg = config or SimConfig()
        c = self.cfg
        self.scene = scene or CrossingScene(c.geometry, c.dims)
        self.ped_norm = Normaliser(pedestrian_features(variant))
        self.veh_norm = Normaliser(vehicle_features(variant))
        self.gait = BallisticGait(n)
        self.ped_kf = BatchKalman(n, 1, c.dt, c.veh_accel_sd)  # pedestrian's belief of the vehicle
        self.veh_kf = BatchKalman(n, 2, c.dt, c.ped_accel_sd)  # driver's belief of the pedestrian
        self._ballistic = np.full(n, variant.ped_ballistic)
        self._rows = np.arange(n)
        z = lambda: np.zeros(n)  # noqa: E731
        self.t, self.ped_x, self.ped_y, self.ped_heading, self.gaze = z(), z(), z(), z(), z()
        self.veh_x, self.veh_y, self.veh_speed, self.veh_accel, self.veh_target = z(), z(), z(), z(), z()
        self.steps = np.zeros(n, dtype=np.int64)
        b = lambda: np.zeros(n, dtype=bool)  # noqa: E731
        self.ped_done, self.veh_done, self.ended, self.collided = b(), b(), b(), b()
        self.nonyield_given, self.veh_in_zone = b(), b()
        self.params = {p: z() for p in PARAM_NAMES}
        self.pop_mu = {p: z() for p in PARAM_NAMES}
        self.pop_sigma = {p: z() for p in PARAM_NAMES}
        self.noise_z = np.zeros((n, c.max_steps + 1, 3))
        # Perceived other agent (filled by _perceive).
        self.veh_x_est, self.veh_v_est, self.veh_x_var, self.veh_v_var = z(), z(), z(), z()
        self.ped_est = np.zeros((n, 4))  # x, y, vx, vy
        self.ped_var = np.zeros((n, 4))

    # --- reset ---------------------------------------------------------------------
    def reset_one(self, i: int, d: EpisodeDraws) -> None:
        """Start episode ``i`` from its draws."""
        s = d.start
        self.t[i] = 0.0
        self.steps[i] = 0
        self.ped_x[i], self.ped_y[i], self.ped_heading[i] = s.ped_x, s.ped_y, s.ped_heading
        self.gaze[i] = 0.0
        self.veh_x[i], self.veh_y[i] = s.veh_x, 0.0
        self.veh_speed[i], self.veh_accel[i], self.veh_target[i] = s.veh_speed, s.veh_accel, s.veh_accel
        for a in (self.ped_done, self.veh_done, self.ended, self.collided, self.nonyield_given):
            a[i] = False
        self.veh_in_zone[i] = bool(zones.veh_in_nonyield_zone(s.veh_x, self.cfg.geometry, self.cfg.dims))
        for p in PARAM_NAMES:
            self.params[p][i] = d.individual[p]
            self.pop_mu[p][i] = d.population.mu[p]
            self.pop_sigma[p][i] = d.population.sigma[p]
        self.noise_z[i] = d.noise_z
        self.gait.reset(np.array([i]), np.array([s.ped_speed]))
        self._reset_beliefs(i, d.belief_z)

    def _reset_beliefs(self, i: int, bz: np.ndarray) -> None:
        """Initial beliefs drawn around the truth (paper, "Bayesian visual perception")."""
        c = self.cfg
        idx = np.array([i])
        sd_v, sd_p = self._noise_sd(idx)
        veh_v = -self.veh_speed[i]  # along +x
        ped_vx, ped_vy = self._ped_velocity(idx)
        if self.variant.kalman:
            mean_v = np.array([[self.veh_x[i] + sd_v[0] * bz[0], veh_v + c.veh_speed_belief_sd * bz[1]]])
            cov_v = np.diag([sd_v[0] ** 2, c.veh_speed_belief_sd**2])[None]
            self.ped_kf.reset(idx, mean_v, cov_v)
            mean_p = np.array([[
                self.ped_x[i] + sd_p[0] * bz[2], self.ped_y[i] + sd_p[0] * bz[3],
                ped_vx[0] + c.ped_speed_belief_sd * bz[4], ped_vy[0] + c.ped_speed_belief_sd * bz[5],
            ]])
            cov_p = np.diag([sd_p[0] ** 2, sd_p[0] ** 2, c.ped_speed_belief_sd**2,
                             c.ped_speed_belief_sd**2])[None]
            self.veh_kf.reset(idx, mean_p, cov_p)
        self._perceive_from(idx, initial=True, z_ped=bz[0:1], z_veh=bz[2:4][None])

    # --- the step pipeline ------------------------------------------------------------
    def step(self, ped_action: np.ndarray, veh_action: np.ndarray) -> StepInfo:
        """Advance all live episodes by one control step. Actions are physical and
        already validated; they are clipped to their ranges here."""
        live = ~self.ended
        ped_live = live & ~self.ped_done
        veh_live = live & ~self.veh_done
        effort = self._actuate_pedestrian(ped_action, ped_live)
        self._actuate_vehicle(veh_action, veh_live)
        dy = self._move(ped_live, veh_live, live)
        collided = self._collide(live)
        self._perceive(live)
        return self._reward_and_terminate(live, ped_live, veh_live, dy, effort, collided)

    def _actuate_pedestrian(self, a: np.ndarray, ped_live: np.ndarray) -> np.ndarray:
        c, v = self.cfg, self.variant
        v_target = np.minimum(np.maximum(a[:, 0], 0.0), c.ped_speed_max)
        turn = np.minimum(np.maximum(a[:, 1], -c.ped_turn_max), c.ped_turn_max)
        v_target = np.where(ped_live, v_target, self.gait.speed)
        new_step, effort_u = self.gait.command(v_target, self._ballistic, with_effort=v.ped_effort)
        new_step = new_step & ped_live
        # Heading is chosen at each decision: every step without ballistic gait,
        # at the onset of each walking step with it.
        decides = new_step if v.ped_ballistic else ped_live
        if decides.any():
            turn_now = np.where(decides, turn, 0.0)
            self.ped_heading = (self.ped_heading + turn_now + np.pi) % (2 * np.pi) - np.pi
        if v.acuity:
            gaze = np.minimum(np.maximum(a[:, 2], -c.gaze_max), c.gaze_max)
            self.gaze = np.where(ped_live, gaze, self.gaze)
        u = np.where(new_step, effort_u, 0.0) if v.ped_effort else np.zeros(self.n)
        return self.params["w_ped"] * u

    def _actuate_vehicle(self, a: np.ndarray, veh_live: np.ndarray) -> None:
        c = self.cfg
        target = np.minimum(np.maximum(a[:, 0], c.veh_accel_min), c.veh_accel_max)
        self.veh_target = np.where(veh_live, target, self.veh_target)
        if self.variant.veh_lowpass:
            new = lowpass_accel(self.veh_accel, self.veh_target, self.params["w_veh"])
        else:
            new = self.veh_target
        self.veh_accel = np.where(veh_live, new, self.veh_accel)

    def _move(self, ped_live: np.ndarray, veh_live: np.ndarray, live: np.ndarray) -> np.ndarray:
        dt = self.cfg.dt
        dist = self.gait.advance(dt) * ped_live
        dx, dy = dist * np.sin(self.ped_heading), dist * np.cos(self.ped_heading)
        self.ped_x = self.ped_x + dx
        self.ped_y = self.ped_y + dy
        x_new, v_new = integrate_vehicle(self.veh_x, self.veh_speed, self.veh_accel, dt)
        self.veh_x = np.where(veh_live, x_new, self.veh_x)
        self.veh_speed = np.where(veh_live, v_new, self.veh_speed)
        self.t = np.where(live, self.t + dt, self.t)
        self.steps = np.where(live, self.steps + 1, self.steps)
        return dy

    def _collide(self, live: np.ndarray) -> np.ndarray:
        """MuJoCo decides: a contact between the two agent bodies."""
        return self.scene.collides(self.ped_x, self.ped_y, self.veh_x, self.veh_y) & live

    # --- perception ---------------------------------------------------------------
    def _ped_velocity(self, idx: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        s, h = self.gait.speed[idx], self.ped_heading[idx]
        return s * np.sin(h), s * np.cos(h)

    def _noise_sd(self, idx: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (1) [x eq. (2) for the pedestrian]: sd of each agent's observation, m."""
        d = np.hypot(self.ped_x[idx] - self.veh_x[idx], self.ped_y[idx] - self.veh_y[idx])
        sd_v = position_noise_sd(np.abs(self.veh_x[idx]), d, PED_EYE_HEIGHT, self.params["nu_ped"][idx])
        if self.variant.acuity:
            ecc = eccentricity_deg(self.ped_x[idx], self.ped_y[idx],
                                   self.ped_heading[idx] + self.gaze[idx],
                                   self.veh_x[idx], self.veh_y[idx])
            sd_v = sd_v * acuity_noise_factor(ecc)
        sd_p = position_noise_sd(np.abs(self.ped_y[idx]), d, DRIVER_EYE_HEIGHT, self.params["nu_veh"][idx])
        return np.maximum(sd_v, _MIN_SD), np.maximum(sd_p, _MIN_SD)

    def _perceive(self, live: np.ndarray) -> None:
        # steps <= max_steps always (episodes end there), and noise_z has max_steps + 1 rows.
        z = self.noise_z[self._rows, self.steps]
        self._perceive_from(slice(None), initial=False, z_ped=z[:, 0], z_veh=z[:, 1:3])

    def _perceive_from(self, idx: np.ndarray | slice, initial: bool, z_ped: np.ndarray,
                       z_veh: np.ndarray) -> None:
        v = self.variant
        veh_x, veh_v = self.veh_x[idx], -self.veh_speed[idx]
        if not v.noise:
            ped_vx, ped_vy = self._ped_velocity(idx)
            self.veh_x_est[idx], self.veh_v_est[idx] = veh_x, veh_v
            self.veh_x_var[idx], self.veh_v_var[idx] = 0.0, 0.0
            self.ped_est[idx, 0], self.ped_est[idx, 1] = self.ped_x[idx], self.ped_y[idx]
            self.ped_est[idx, 2], self.ped_est[idx, 3] = ped_vx, ped_vy
            self.ped_var[idx] = 0.0
            return
        sd_v, sd_p = self._noise_sd(idx)
        meas_v = veh_x + sd_v * z_ped
        meas_p = np.empty((len(sd_p), 2))
        meas_p[:, 0], meas_p[:, 1] = self.ped_x[idx], self.ped_y[idx]
        meas_p += sd_p[:, None] * z_veh
        if v.kalman:
            if not initial:  # the initial belief is the prior; updates start at step 1
                self.ped_kf.predict_update(meas_v, sd_v)
                self.veh_kf.predict_update(meas_p, sd_p)
            pk, vk = self.ped_kf, self.veh_kf
            self.veh_x_est[idx], self.veh_v_est[idx] = pk.pos[idx], pk.vel[idx]
            self.veh_x_var[idx], self.veh_v_var[idx] = pk.pos_var[idx], pk.vel_var[idx]
            self.ped_est[idx, :2], self.ped_est[idx, 2:] = vk.pos[idx], vk.vel[idx]
            self.ped_var[idx, :2], self.ped_var[idx, 2:] = vk.pos_var[idx], vk.vel_var[idx]
        else:  # noise only: the raw measurement, its variance, and the true speed
            ped_vx, ped_vy = self._ped_velocity(idx)
            self.veh_x_est[idx], self.veh_v_est[idx] = meas_v, veh_v
            self.veh_x_var[idx], self.veh_v_var[idx] = sd_v**2, 0.0
            self.ped_est[idx] = np.concatenate([meas_p, np.stack([ped_vx, ped_vy], -1)], -1)
            self.ped_var[idx] = np.stack([sd_p**2, sd_p**2, 0 * sd_p, 0 * sd_p], -1)

    # --- reward and termination -----------------------------------------------------
    def _reward_and_terminate(self, live: np.ndarray, ped_live: np.ndarray, veh_live: np.ndarray,
                              dy: np.ndarray, effort: np.ndarray, collided: np.ndarray) -> StepInfo:
        c, g, dims = self.cfg, self.cfg.geometry, self.cfg.dims
        no_collision = ~collided
        ped_arrived = ped_live & zones.ped_at_goal(self.ped_y, g) & no_collision
        veh_arrived = veh_live & zones.veh_at_goal(self.veh_x, g, dims) & no_collision
        in_zone = zones.veh_in_nonyield_zone(self.veh_x, g, dims)
        entering = in_zone & ~self.veh_in_zone & veh_live & ~self.nonyield_given
        if entering.any():  # rare: only the step the vehicle enters the zone
            nonyield = entering & zones.ped_near_crossing(self.ped_x, self.ped_y, g) & ~self.ped_done
        else:
            nonyield = entering
        self.nonyield_given |= nonyield
        self.veh_in_zone = in_zone
        off = ped_live & zones.ped_on_road_off_crossing(self.ped_x, self.ped_y, g)
        ped_terms = pedestrian_terms(c.reward, self.t, ped_arrived, dy * ped_live, effort * ped_live,
                                     off, collided & ped_live)
        veh_terms = vehicle_terms(c.reward, self.t, veh_arrived, nonyield, collided & veh_live)
        self.collided |= collided
        self.ped_done |= ped_arrived
        self.veh_done |= veh_arrived
        both_done = self.ped_done & self.veh_done
        truncated = live & no_collision & (self.steps >= c.max_steps) & ~both_done
        ended_now = live & (collided | truncated | both_done)
        self.ended |= ended_now
        return StepInfo(
            ped_reward=total(ped_terms), veh_reward=total(veh_terms),
            ped_terms=ped_terms, veh_terms=veh_terms,
            ped_done=ped_live & (ped_arrived | ended_now),
            veh_done=veh_live & (veh_arrived | ended_now),
            collided=collided, truncated=truncated, ended=ended_now,
        )

    # --- observations -------------------------------------------------------------
    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised observations (N, k_ped), (N, k_veh)."""
        ped = {
            "t": self.t, "ped_x": self.ped_x, "ped_y": self.ped_y, "ped_speed": self.gait.speed,
            "ped_heading": self.ped_heading, "gaze": self.gaze,
            "veh_x_est": self.veh_x_est, "veh_speed_est": -self.veh_v_est,
            "veh_x_var": self.veh_x_var, "veh_speed_var": self.veh_v_var,
            "step_time_left": self.gait.step_time_left,
            "nu_ped": self.params["nu_ped"], "w_ped": self.params["w_ped"],
            "mu_nu_veh": self.pop_mu["nu_veh"], "sigma_nu_veh": self.pop_sigma["nu_veh"],
            "mu_w_veh": self.pop_mu["w_veh"], "sigma_w_veh": self.pop_sigma["w_veh"],
        }
        veh = {
            "t": self.t, "veh_x": self.veh_x, "veh_speed": self.veh_speed,
            "veh_accel": self.veh_accel, "veh_target_accel": self.veh_target,
            "ped_x_est": self.ped_est[:, 0], "ped_y_est": self.ped_est[:, 1],
            "ped_vx_est": self.ped_est[:, 2], "ped_vy_est": self.ped_est[:, 3],
            "ped_x_var": self.ped_var[:, 0], "ped_y_var": self.ped_var[:, 1],
            "ped_vx_var": self.ped_var[:, 2], "ped_vy_var": self.ped_var[:, 3],
            "ped_heading": self.ped_heading,
            "nu_veh": self.params["nu_veh"], "w_veh": self.params["w_veh"],
            "mu_nu_ped": self.pop_mu["nu_ped"], "sigma_nu_ped": self.pop_sigma["nu_ped"],
            "mu_w_ped": self.pop_mu["w_ped"], "sigma_w_ped": self.pop_sigma["w_ped"],
        }
        return self.ped_norm(ped), self.veh_norm(veh)
