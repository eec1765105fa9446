"""Batched simulator core: N independent crossing episodes stepped in lockstep.

``CrossingEnv`` is this core with N = 1, and the batched rollout evaluator is the
same core with N = rollouts, so both give the same trajectories by construction.
All randomness of an episode is drawn at reset, from that episode's own
generator, by :func:`draw_episode` (population, individual parameters, start
state, initial-belief and observation noise), so stepping draws nothing.

``step()`` is a fixed pipeline: actuate -> move -> collide (the agents, then the context
road users of a run with context) -> perceive -> reward -> terminate.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from pedmujoco.humans.driver import integrate_vehicle, lowpass_accel
from pedmujoco.humans.perception import BatchKalman
from pedmujoco.humans.vision import fixation_gaze
from pedmujoco.humans.walking import BallisticGait
from pedmujoco.sim.checkpoint import load_sim_state, sim_state
from pedmujoco.sim.config import ActionBounds, EpisodeDraws, SimConfig, action_bounds, draw_episode
from pedmujoco.sim.context import ContextBank, context_slots
from pedmujoco.sim.perceive import Percept, belief_percept, observation_sd, true_positions, true_velocities
from pedmujoco.sim.rows import EPISODE_ROW, EPISODE_ROWS, NU_ROWS, PERCEIVED, RAW_ROWS, RAW_SIGN
from pedmujoco.task.observations import Normaliser, observation_plan, pedestrian_features, vehicle_features
from pedmujoco.task.outcome import detect_events, episode_costs, reward_terms, terminate
from pedmujoco.task.rewards import total
from pedmujoco.task.variants import Variant
from pedmujoco.tools.numeric import ONE, PI, TWO_PI, ZERO, any_true, clip, const
from pedmujoco.world import zones
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.state import Live, PedState, VehState

# Re-exported from pedmujoco.sim.config, .rows, .perceive and pedmujoco.world.state, .context: every caller
# of the simulator needs them with it.
__all__ = ["EPISODE_ROWS", "PERCEIVED", "RAW_ROWS", "ActionBounds", "BatchSim", "ContextReplay",
           "EpisodeDraws", "PedState", "Percept", "SimConfig", "StepInfo", "VehState", "action_bounds",
           "draw_episode"]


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
    context_collided: np.ndarray | None = None  # the vehicle hit a context body (runs with context)


class BatchSim:
    """State of N episodes as arrays of shape (N,); one variant for the whole batch.

    Each agent's arrays are a record (``sim.ped``: :class:`PedState`, ``sim.veh``:
    :class:`VehState`); the episode's own (``t``, ``steps``, ``collided``, ``ended``) are here."""

    def __init__(self, n: int, variant: Variant, config: SimConfig | None = None,
                 scene: CrossingScene | None = None) -> None:
        self.n, self.variant, self.cfg = n, variant, config or SimConfig()
        c = self.cfg
        self.scene = scene or CrossingScene(c.geometry, c.dims, context_slots=context_slots(c))
        self.ped_norm = Normaliser(pedestrian_features(variant, c.extent))
        main_veh = Normaliser(vehicle_features(variant, c.extent))
        self._obs_scale, self._obs_offset, self._ped_rows, self._veh_rows = observation_plan(
            RAW_ROWS, RAW_SIGN[:, 0], self.ped_norm, main_veh)
        # Runs with context only (context_k > 0): the replayed road users, K listed after the driver's own.
        self.context = ContextBank(n, variant, c, self.scene) if c.context_k else None
        self.veh_norm = Normaliser(main_veh.features + (self.context.features if self.context else []))
        self.gait = BallisticGait(n, dt=c.dt)
        # Per-step constants as arrays (pedmujoco.tools.numeric): action bounds, dt.
        self.action_bounds = action_bounds(variant, c)
        self._dt = const(c.dt)
        self._reward = c.reward_in_force()  # the right of way's terms (SimConfig.right_of_way)
        # Both agents' beliefs in one bank, one axis per PERCEIVED coordinate.
        self.belief = BatchKalman(n, len(PERCEIVED), c.dt,
                                  (c.veh_accel_sd, c.ped_accel_sd, c.ped_accel_sd))
        # m, (observer, 1): the heights the scene's eye cameras sit at, so eq. (1) and the
        # rendered views agree when AgentDims changes.
        self._eye_height = np.array([[c.dims.ped_eye_height], [c.dims.driver_eye_height]])
        self._ballistic = np.full(n, variant.ped_ballistic)
        self._rows = np.arange(n)
        self.ped, self.veh = PedState.zeros(n), VehState.zeros(n)  # each agent's arrays (world/state.py)
        self.t = np.zeros(n)  # s; the episode's own: time, steps, collision and end latches
        self.steps = np.zeros(n, dtype=np.int64)
        self.ended, self.collided = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        self.noise_z = np.zeros((n, c.max_steps + 1, len(PERCEIVED)))
        # The per-episode values, rows as EPISODE_ROWS: the one copy eq. (1), the effort and
        # low-pass weights, the observations and the traces all read (by name).
        self.episode = np.zeros((len(EPISODE_ROWS), n))
        zeros3 = np.zeros((n, len(PERCEIVED)))
        self.percept = Percept(zeros3, zeros3, zeros3, zeros3)  # set by _perceive

    # --- reset ---------------------------------------------------------------------
    def reset_one(self, i: int, d: EpisodeDraws, context: ContextReplay | None = None) -> None:
        """Start episode ``i`` from its draws, replaying ``context`` (runs with context only;
        its noise drawn by ``draw_episode(..., n_context_peds=context_noise_count(...))``)."""
        s, ped, veh = d.start, self.ped, self.veh
        self.t[i], self.steps[i] = 0.0, 0
        ped.x[i], ped.y[i], ped.heading[i] = s.ped_x, s.ped_y, s.ped_heading
        veh.x[i], veh.y[i] = s.veh_x, 0.0
        # The gaze at reset: a look at the vehicle, or straight ahead (SimConfig.initial_belief).
        look = self.variant.acuity and self.cfg.initial_belief == "fixation"
        ped.gaze[i] = fixation_gaze(s.ped_x, s.ped_y, s.ped_heading, s.veh_x, 0.0, self.cfg.gaze_max) \
            if look else 0.0
        veh.speed[i], veh.accel[i], veh.target[i] = s.veh_speed, s.veh_accel, s.veh_accel
        for a in (ped.done, veh.done, self.ended, self.collided, veh.nonyield_given):
            a[i] = False
        veh.in_zone[i] = bool(zones.veh_in_nonyield_zone(s.veh_x, self.cfg.geometry, self.cfg.dims))
        self.episode[:, i] = [d.value(name) for name in EPISODE_ROWS]
        self.noise_z[i] = d.noise_z
        self.gait.reset(np.array([i]), np.array([s.ped_speed]))
        if self.variant.kalman:
            self._reset_belief(i, d.belief_z)
        else:  # the percept is a function of the state (and of noise_z[i, 0] at step 0)
            self._perceive(context=False)
        self.load_context(i, d, context)

    def load_context(self, i: int, d: EpisodeDraws, context: ContextReplay | None) -> None:
        """Episode ``i`` (just reset) replays ``context``; refused in a run without context."""
        if self.context is not None:
            self.context.load(i, context, d, self.veh.x[i], self.veh.y[i], self.episode_value("nu_veh")[i])
        elif context is not None:
            raise ValueError("context given to a run without context: set SimConfig.context_k > 0")

    def _reset_belief(self, i: int, bz: np.ndarray) -> None:
        """Initial beliefs drawn around the truth (paper, "Bayesian visual perception"):
        position sd that of the first observation, speed sd from SimConfig."""
        c = self.cfg
        pos_sd = self._observation_sd()[i]
        vel_sd = np.array([c.veh_speed_belief_sd, c.ped_speed_belief_sd, c.ped_speed_belief_sd])
        # bz order: vehicle x, vehicle speed, pedestrian x, y, vx, vy
        z_pos, z_vel = bz[[0, 2, 3]], bz[[1, 4, 5]]
        mean = np.concatenate([true_positions(self.ped, self.veh)[i] + pos_sd * z_pos,
                               true_velocities(self.ped, self.veh, self.gait.speed)[i] + vel_sd * z_vel])
        cov = np.diag(np.concatenate([pos_sd, vel_sd]) ** 2)
        self.belief.reset(np.array([i]), mean[None], cov[None])
        self.percept = belief_percept(self.belief)

    # --- the step pipeline ------------------------------------------------------------
    def step(self, ped_action: np.ndarray, veh_action: np.ndarray) -> StepInfo:
        """Advance all live episodes by one control step. Actions are physical and
        already validated; they are clipped to their ranges here."""
        episode = ~self.ended
        live = Live(episode, episode & ~self.ped.done, episode & ~self.veh.done)
        effort = self._actuate_pedestrian(ped_action, live.ped)
        self._actuate_vehicle(veh_action, live.veh)
        dy = self._move(live)
        collided = self._collide(episode)
        hit = self._collide_context(live.veh)
        self._perceive()
        return self._reward_and_terminate(live, dy, effort, collided, hit)

    def _actuate_pedestrian(self, a: np.ndarray, ped_live: np.ndarray) -> np.ndarray:
        """Speed command through the gait, heading change, gaze; returns the weighted effort."""
        v, ped = self.variant, self.ped
        b = self.action_bounds
        a = clip(a, b.ped_low, b.ped_high)
        v_target = np.where(ped_live, a[:, 0], self.gait.speed)
        new_step, effort_u = self.gait.command(v_target, self._ballistic, with_effort=v.ped_effort)
        new_step = new_step & ped_live
        # Heading is chosen at each decision: every step without ballistic gait,
        # at the onset of each walking step with it.
        decides = new_step if v.ped_ballistic else ped_live
        if any_true(decides):
            turn_now = np.where(decides, a[:, 1], ZERO)
            ped.heading = (ped.heading + turn_now + PI) % TWO_PI - PI
        if v.acuity:
            ped.gaze = np.where(ped_live, a[:, 2], ped.gaze)
        if not v.ped_effort:
            return np.zeros(self.n)
        return self.episode[EPISODE_ROW["w_ped"]] * np.where(new_step, effort_u, ZERO)

    def _actuate_vehicle(self, a: np.ndarray, veh_live: np.ndarray) -> None:
        b, veh = self.action_bounds, self.veh
        target = clip(a[:, 0], b.veh_low, b.veh_high)
        veh.target = np.where(veh_live, target, veh.target)
        if self.variant.veh_lowpass:
            new = lowpass_accel(veh.accel, veh.target, self.episode[EPISODE_ROW["w_veh"]])
        else:
            new = veh.target
        veh.accel = np.where(veh_live, new, veh.accel)

    def _move(self, live: Live) -> np.ndarray:
        dt, ped, veh = self._dt, self.ped, self.veh
        dist = self.gait.advance(self.cfg.dt) * live.ped
        dx, dy = dist * np.sin(ped.heading), dist * np.cos(ped.heading)
        ped.x = ped.x + dx
        ped.y = ped.y + dy
        x_new, v_new = integrate_vehicle(veh.x, veh.speed, veh.accel, dt)
        veh.x = np.where(live.veh, x_new, veh.x)
        veh.speed = np.where(live.veh, v_new, veh.speed)
        self.t = np.where(live.episode, self.t + dt, self.t)
        self.steps = self.steps + live.episode
        return dy

    def _collide(self, live: np.ndarray) -> np.ndarray:
        """MuJoCo decides: a contact between the two agent bodies."""
        return self.scene.collides(self.ped.x, self.ped.y, self.veh.x, self.veh.y) & live

    def _collide_context(self, live: np.ndarray) -> np.ndarray | None:
        """MuJoCo decides: the vehicle touches a replayed body (None in a run without context)."""
        return None if self.context is None else self.context.collide(self.steps, self.veh, live)

    # --- perception ---------------------------------------------------------------
    def _observation_sd(self) -> np.ndarray:
        """Eq. (1) [x eq. (2)]: sd (m) of each observed coordinate, (N, 3) (``sim/perceive.py``)."""
        nu = self.episode[NU_ROWS]  # rad, rows nu_ped, nu_veh: (observer, N)
        return observation_sd(self.ped, self.veh, nu, self._eye_height, self.variant.acuity)

    def _perceive(self, context: bool = True) -> None:
        """Set the percept of every env: truth, raw observation or Kalman belief (``context``:
        and of the context pedestrians, except at a reset, where ``load_context`` sets it)."""
        v, ped, veh = self.variant, self.ped, self.veh
        if self.context is not None and context:  # the driver's percept of the context, same path
            self.context.perceive(self.steps, veh.x, veh.y, self.episode[EPISODE_ROW["nu_veh"]])
        if not v.noise:
            zeros = np.zeros((self.n, len(PERCEIVED)))
            self.percept = Percept(true_positions(ped, veh), true_velocities(ped, veh, self.gait.speed),
                                   zeros, zeros)
            return
        sd = self._observation_sd()
        # steps <= max_steps always (episodes end there), and noise_z has max_steps + 1 rows.
        z = true_positions(ped, veh) + sd * self.noise_z[self._rows, self.steps]
        if v.kalman:
            self.belief.predict_update(z, sd)
            self.percept = belief_percept(self.belief)
        else:  # noise only: the raw observation, its variance, and the true velocity
            self.percept = Percept(z, true_velocities(ped, veh, self.gait.speed), sd * sd, np.zeros_like(sd))

    # --- reward and termination -----------------------------------------------------
    def _reward_and_terminate(self, live: Live, dy: np.ndarray, effort: np.ndarray,
                              collided: np.ndarray, hit: np.ndarray | None = None) -> StepInfo:
        """Events -> reward terms -> termination (pedmujoco.task.outcome), then the latches;
        ``hit``: the vehicle touched a context body (runs with context)."""
        c, ped, veh = self.cfg, self.ped, self.veh
        ev = detect_events(c.geometry, c.dims, ped, veh, collided, live, hit)
        costs = episode_costs(self.variant, self.episode_value, veh.accel, c.dt, live.veh)
        ped_terms, veh_terms = reward_terms(self._reward, self.t, ev, dy, effort, live, costs)
        end = terminate(ev, live, ped, veh, self.steps, c.max_steps, self.collided, self.ended)
        veh.in_zone, veh.nonyield_given = ev.veh_in_zone, ev.nonyield_given
        ped.done, veh.done, self.collided, self.ended = end.ped_done, end.veh_done, end.collided, end.ended
        if hit is not None and self.context is not None:
            self.context.collided = self.context.collided | hit
        return StepInfo(
            ped_reward=total(ped_terms), veh_reward=total(veh_terms),
            ped_terms=ped_terms, veh_terms=veh_terms, ped_done=end.ped_left_now,
            veh_done=end.veh_left_now, collided=collided, truncated=end.truncated, ended=end.ended_now,
            context_collided=hit)

    # --- observations -------------------------------------------------------------
    def episode_value(self, name: str) -> np.ndarray:
        """(N,) a parameter (``nu_ped``) or a population statistic (``mu_nu_ped``), by name."""
        try:
            return self.episode[EPISODE_ROW[name]]
        except KeyError:
            raise KeyError(f"unknown per-episode value {name!r}; known: {', '.join(EPISODE_ROWS)}") from None

    # --- checkpoints (sim/checkpoint.py) ------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        """Everything that changes while stepping, by name (copies): what a checkpoint saves.
        Construction inputs (variant, config, scene) are not state: the loader builds the
        sim from the run's saved settings and then loads this into it."""
        return sim_state(self)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`; a state of another version, size or variant is refused."""
        load_sim_state(self, state)

    def _raw_matrix(self) -> np.ndarray:
        """(len(RAW_ROWS), N): every observable quantity, rows as RAW_ROWS."""
        p = self.percept
        ped, veh = self.ped, self.veh
        state = np.array((self.t, ped.x, ped.y, self.gait.speed, ped.heading, ped.gaze,
                          self.gait.step_time_left, veh.x, veh.speed, veh.accel, veh.target))
        return np.concatenate((state, p.pos.T, p.vel.T, p.pos_var.T, p.vel_var.T, self.episode))

    def raw_features(self) -> dict[str, np.ndarray]:
        """Every observable feature of both agents by name, physical units, (N,) each."""
        raw = dict(zip(RAW_ROWS, self._raw_matrix() * RAW_SIGN, strict=True))
        if self.context is not None:  # the K listed context pedestrians, slot by slot
            names = self.veh_norm.names[len(self._veh_rows):]
            raw.update(zip(names, self.context.raw(self.veh.x).reshape(self.n, -1).T, strict=True))
        return raw

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Normalised observations (N, k_ped), (N, k_veh), columns as ``ped_norm`` and
        ``veh_norm`` name them, clipped to [0, 1]."""
        x = self._raw_matrix() * self._obs_scale + self._obs_offset
        x = clip(x, ZERO, ONE)
        o_veh = np.ascontiguousarray(x[self._veh_rows].T)
        if self.context is not None:
            o_veh = np.concatenate([o_veh, self.context.observe(self.veh.x)], axis=1)
        return np.ascontiguousarray(x[self._ped_rows].T), o_veh
