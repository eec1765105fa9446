"""The context road users of N episodes: replayed bodies, their collisions with the vehicle,
the driver's percept of the pedestrians among them, and the observed nearest K.

Why its own bank: a run with context (``SimConfig.context_k > 0``) adds per episode M replayed
tracks over the whole episode; their storage, the collision broad phase, the perception
and the selection are one job apart from the two agents' step, and a run without context
must not pay for (or change by a bit) any of it: ``BatchSim`` makes no bank then.

Per step ``s`` (time ``s * dt``) a track is where its replay puts it, if its replay is valid
there. The driver perceives the context pedestrians through the main pedestrian's path of
the variant: the truth (no noise), the raw eq. (1) observation (noise without Kalman), or a
Kalman belief per track (started around the truth when the track appears, as the main
pedestrian's is at reset; dropped when it vanishes). docs/environment.md "Context road users".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pedmujoco.humans.perception import BatchKalman
from pedmujoco.humans.vision import position_noise_sd
from pedmujoco.sim.config import EpisodeDraws, SimConfig
from pedmujoco.task.observations import Feature, context_features, context_slot_features
from pedmujoco.task.variants import Variant
from pedmujoco.tools.numeric import ONE, ZERO, any_true, clip
from pedmujoco.tools.state_dict import get_arrays, set_arrays
from pedmujoco.world import zones
from pedmujoco.world.context import KIND_PED, ContextReplay
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.state import VehState

_MIN_SD = 1e-3  # m, the floor of pedmujoco.sim.perceive on the observation noise
_BROADPHASE_MARGIN = 0.5  # m, as the agents' broad phase (pedmujoco.world.scene)
CONTEXT_SLOTS = 8  # context bodies of each kind in the scene per mj_collision (more: more rounds)


def context_slots(cfg: SimConfig) -> int:
    """The context bodies of each kind the scene of a run needs: none without context."""
    return CONTEXT_SLOTS if cfg.context_k else 0


class ContextBank:
    """M context tracks of each of N episodes (M grows to the largest replay loaded)."""

    # The replays (set by load), per episode and track [and step]:
    kind: np.ndarray  # (N, M) int8, KIND_PED or KIND_VEH
    pos: np.ndarray  # (N, M, T, 2) m
    vel: np.ndarray  # (N, M, T, 2) m/s
    heading: np.ndarray  # (N, M, T) rad, math convention
    valid: np.ndarray  # (N, M, T) bool
    noise_z: np.ndarray  # (N, M, T, 2) the driver's observation noise (standard normals)
    belief_z: np.ndarray  # (N, M, 2) its initial velocity belief's (standard normals)
    # The driver's percept now, per episode and track:
    present: np.ndarray  # (N, M) bool: a context pedestrian exists now
    est_pos: np.ndarray  # (N, M, 2) m
    est_vel: np.ndarray  # (N, M, 2) m/s
    pos_var: np.ndarray  # (N, M, 2) m^2
    vel_var: np.ndarray  # (N, M, 2) (m/s)^2
    belief: BatchKalman  # (N * M) beliefs of 2 axes, Kalman variants only

    def __init__(self, n: int, variant: Variant, cfg: SimConfig, scene: CrossingScene) -> None:
        self.n, self.k, self.variant, self.cfg, self.scene = n, cfg.context_k, variant, cfg, scene
        self.n_steps = cfg.max_steps + 1
        self.slot_features: list[Feature] = context_slot_features(variant, cfg.extent, 1)
        self.features: list[Feature] = context_features(variant, cfg.extent, self.k)  # the K slots
        self._low = np.array([f.low for f in self.slot_features])
        self._inv_span = 1.0 / np.array([f.high - f.low for f in self.slot_features])
        d = cfg.dims
        half_diag = np.hypot(d.veh_length, d.veh_width) / 2  # m, a context vehicle at any yaw
        # m, per kind (ped, veh): centre distance beyond which no contact is possible, per axis
        self._reach = _BROADPHASE_MARGIN + np.array(
            [[d.veh_length / 2 + d.ped_radius, d.veh_width / 2 + d.ped_radius],
             [d.veh_length / 2 + half_diag, d.veh_width / 2 + half_diag]])
        self._eye_height = d.driver_eye_height
        self._rows = np.arange(n)
        self.collided = np.zeros(n, dtype=bool)  # latch: the vehicle hit a context body
        self._allocate(0)

    def _allocate(self, m: int) -> None:
        """Storage for ``m`` tracks per episode, the tracks loaded so far kept."""
        n, t, old = self.n, self.n_steps, getattr(self, "m", 0)
        new: dict[str, np.ndarray] = {"kind": np.zeros((n, m), np.int8), "pos": np.zeros((n, m, t, 2)),
               "vel": np.zeros((n, m, t, 2)), "heading": np.zeros((n, m, t)),
               "valid": np.zeros((n, m, t), dtype=bool), "noise_z": np.zeros((n, m, t, 2)),
               "belief_z": np.zeros((n, m, 2)), "present": np.zeros((n, m), dtype=bool),
               "est_pos": np.zeros((n, m, 2)), "est_vel": np.zeros((n, m, 2)),
               "pos_var": np.zeros((n, m, 2)), "vel_var": np.zeros((n, m, 2))}
        for name, a in new.items():
            if old:
                a[:, :old] = getattr(self, name)
            setattr(self, name, a)
        self.m = m
        if self.variant.kalman:
            belief = BatchKalman(n * m, 2, self.cfg.dt, self.cfg.ped_accel_sd)
            if old:
                for key, a in self.belief.state_dict().items():
                    full: np.ndarray = getattr(belief, key).reshape(n, m, 2)
                    full[:, :old] = a.reshape(n, old, 2)
            self.belief = belief

    # --- reset ---------------------------------------------------------------------
    def load(self, i: int, replay: ContextReplay | None, d: EpisodeDraws, veh_x: float, veh_y: float,
             nu_veh: float) -> None:
        """Episode ``i`` replays ``replay`` (None: no context) with the context noise of ``d``;
        its percept at step 0 is set."""
        r = replay if replay is not None else ContextReplay.empty(self.n_steps)
        r.check()
        if r.n_tracks > self.m:
            self._allocate(r.n_tracks)
        mt, t = r.n_tracks, min(r.n_steps, self.n_steps)
        self.valid[i] = False
        self.kind[i, :mt] = r.kind
        self.pos[i, :mt, :t], self.vel[i, :mt, :t] = r.pos[:, :t], r.vel[:, :t]
        self.heading[i, :mt, :t], self.valid[i, :mt, :t] = r.heading[:, :t], r.valid[:, :t]
        if mt and self.variant.noise:
            if d.context_noise_z is None or d.context_belief_z is None or len(d.context_noise_z) != mt:
                raise ValueError(f"context of {mt} tracks needs draws made with draw_episode(..., "
                                 f"n_context={mt})")
            self.noise_z[i, :mt], self.belief_z[i, :mt] = d.context_noise_z, d.context_belief_z
        self.collided[i] = False
        self.present[i] = False
        row = np.array([i])
        self._perceive_rows(row, np.zeros(1, np.int64), np.array([veh_x]), np.array([veh_y]),
                            np.array([nu_veh]), restart=True)

    # --- collisions ------------------------------------------------------------------
    def collide(self, steps: np.ndarray, veh: VehState, live: np.ndarray) -> np.ndarray:
        """(N,) bool: MuJoCo finds the vehicle touching a context body at this step (``live``)."""
        out = np.zeros(self.n, dtype=bool)
        veh_x, veh_y = veh.x, veh.y
        if not self.m:
            return out
        r = self._rows
        pos, valid = self.pos[r, :, steps], self.valid[r, :, steps]  # (N, M, 2), (N, M)
        reach = self._reach[self.kind]  # (N, M, 2)
        near = valid & live[:, None] & (np.abs(pos[..., 0] - veh_x[:, None]) < reach[..., 0]) \
            & (np.abs(pos[..., 1] - veh_y[:, None]) < reach[..., 1])
        if not any_true(near):  # the common case: every body metres from the vehicle
            return out
        for i in np.flatnonzero(near.any(axis=1)):
            cols = np.flatnonzero(near[i])
            hits = self.scene.context_contacts(float(veh_x[i]), float(veh_y[i]), self.kind[i, cols],
                                               pos[i, cols, 0], pos[i, cols, 1],
                                               self.heading[i, cols, steps[i]])
            out[i] = bool(hits.any())
        return out

    # --- perception -------------------------------------------------------------------
    def perceive(self, steps: np.ndarray, veh_x: np.ndarray, veh_y: np.ndarray, nu_veh: np.ndarray) -> None:
        """The driver's percept of every context pedestrian at this step."""
        if self.m:
            self._perceive_rows(self._rows, steps, veh_x, veh_y, nu_veh, restart=False)

    def _perceive_rows(self, rows: np.ndarray, steps: np.ndarray, veh_x: np.ndarray, veh_y: np.ndarray,
                       nu_veh: np.ndarray, restart: bool) -> None:
        """Truth, raw observation or Kalman belief of the tracks of ``rows`` at ``steps``;
        ``restart``: the episodes start (every present track's belief begins now)."""
        if not self.m:
            return
        v = self.variant
        pos, vel = self.pos[rows, :, steps], self.vel[rows, :, steps]  # (R, M, 2)
        present = self.valid[rows, :, steps] & (self.kind[rows] == KIND_PED)
        if not v.noise:
            self.est_pos[rows], self.est_vel[rows] = pos, vel
            self.present[rows] = present
            return
        d = np.hypot(pos[..., 0] - veh_x[:, None], pos[..., 1] - veh_y[:, None])
        sd = np.maximum(position_noise_sd(pos[..., 1], d, self._eye_height, nu_veh[:, None]), _MIN_SD)
        z = pos + sd[..., None] * self.noise_z[rows, :, steps]
        var = np.repeat((sd * sd)[..., None], 2, axis=2)
        if not v.kalman:  # noise only: the raw observation, its variance, the true velocity
            self.est_pos[rows], self.est_vel[rows], self.pos_var[rows] = z, vel, var
            self.present[rows] = present
            return
        b, m = self.belief, self.m
        if not restart:  # every row: one fused step of the whole bank
            b.predict_update(z.reshape(-1, 2), sd.reshape(-1))
        new = present & (~self.present[rows] | restart)  # tracks that appear now: a fresh belief
        if any_true(new):
            ri, ti = np.nonzero(new)
            vel_sd = self.cfg.ped_speed_belief_sd
            mean = np.concatenate([z[ri, ti], vel[ri, ti] + vel_sd * self.belief_z[rows[ri], ti]], axis=1)
            cov = np.zeros((len(ri), 4, 4))
            cov[:, [0, 1, 2, 3], [0, 1, 2, 3]] = np.c_[var[ri, ti], np.full((len(ri), 2), vel_sd**2)]
            b.reset(rows[ri] * m + ti, mean, cov)
        self.present[rows] = present
        shape = (self.n, m, 2)
        for name, src in (("est_pos", b.pos), ("est_vel", b.vel), ("pos_var", b.pos_var),
                          ("vel_var", b.vel_var)):
            getattr(self, name)[rows] = src.reshape(shape)[rows]

    # --- observation --------------------------------------------------------------------
    def listed(self, veh_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, K) track indices of the nearest K perceived pedestrians ahead in the lane,
        nearest first (by the perceived x), and (N, K) bool: the slot holds one (else padding)."""
        g, dims = self.cfg.geometry, self.cfg.dims
        x, y = self.est_pos[..., 0], self.est_pos[..., 1]
        ok = self.present & zones.ahead_in_lane(x, y, veh_x[:, None], g, dims)
        gap = np.where(ok, veh_x[:, None] - dims.veh_length / 2 - x, np.inf)  # m, ahead of the front
        if self.m < self.k:
            gap = np.concatenate([gap, np.full((self.n, self.k - self.m), np.inf)], axis=1)
        order = np.argsort(gap, axis=1, kind="stable")[:, :self.k]
        return np.minimum(order, max(self.m - 1, 0)), np.isfinite(np.take_along_axis(gap, order, axis=1))

    def raw(self, veh_x: np.ndarray) -> np.ndarray:
        """(N, K, F) the listed pedestrians' features in physical units, as ``slot_features``
        (a padded slot holds each feature's low end, which normalises to 0)."""
        idx, mask = self.listed(veh_x)
        cols = [self.est_pos, self.est_vel] + ([self.pos_var, self.vel_var] if self.variant.noise else [])
        if self.m:
            per_track = np.concatenate(cols, axis=2)  # (N, M, F - 1)
            feats = np.take_along_axis(per_track, idx[..., None], axis=1)
        else:
            feats = np.zeros((self.n, self.k, len(self.slot_features) - 1))
        raw = np.concatenate([np.ones((self.n, self.k, 1)), feats], axis=2)
        return np.where(mask[..., None], raw, self._low)

    def observe(self, veh_x: np.ndarray) -> np.ndarray:
        """(N, K * F) normalised to [0, 1], slot by slot (``context_features``' order)."""
        x = clip((self.raw(veh_x) - self._low) * self._inv_span, ZERO, ONE)
        return x.reshape(self.n, -1)

    # --- checkpoints -----------------------------------------------------------------
    _STATE = ("kind", "pos", "vel", "heading", "valid", "noise_z", "belief_z", "present", "est_pos",
              "est_vel", "pos_var", "vel_var", "collided")

    def state_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"m": self.m, "arrays": get_arrays(self, self._STATE)}
        if self.variant.kalman:
            out["belief"] = self.belief.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.m = 0  # fresh storage of the saved size (set_arrays checks the shapes)
        self._allocate(int(state["m"]))
        set_arrays(self, self._STATE, state["arrays"], "ContextBank")
        if self.variant.kalman:
            self.belief.load_state_dict(state["belief"])
