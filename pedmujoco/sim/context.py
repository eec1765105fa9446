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
from pedmujoco.sim.context_contacts import contact_reach, vehicle_hits
from pedmujoco.task.observations import Feature, context_features, context_slot_features
from pedmujoco.task.variants import Variant
from pedmujoco.tools.numeric import ONE, ZERO, any_true, clip
from pedmujoco.tools.state_dict import get_arrays, set_arrays
from pedmujoco.world import zones
from pedmujoco.world.context import KIND_PED, ContextReplay
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.state import VehState

_MIN_SD = 1e-3  # m, the floor of pedmujoco.sim.perceive on the observation noise
_FAR = 1e9  # m: the broad phase's position of a track that does not exist at a step
CONTEXT_SLOTS = 8  # context bodies of each kind in the scene per mj_collision (more: more rounds)


def _layout(n: int, t: int, m: int, mp: int) -> dict[str, tuple[tuple[int, ...], type]]:
    """Shape and dtype of each array of a bank of N episodes, T steps, M tracks of which the
    first Mp columns are perceived."""
    f, b = float, bool
    return {"kind": ((n, m), np.int8), "reach_x": ((n, m), f),
            "reach_y": ((n, m), f), "x": ((n, t, m), f), "y": ((n, t, m), f),
            "pos": ((n, t, mp, 2), f), "vel": ((n, t, mp, 2), f), "heading": ((n, t, m), f),
            "valid": ((n, t, mp), b), "noise_z": ((n, t, mp, 2), f), "belief_z": ((n, mp, 2), f),
            "present": ((n, mp), b), "est_pos": ((n, mp, 2), f), "est_vel": ((n, mp, 2), f),
            "pos_var": ((n, mp, 2), f), "vel_var": ((n, mp, 2), f)}


def context_noise_count(variant: Variant, replay: ContextReplay | None) -> int:
    """``draw_episode``'s ``n_context_peds`` for an episode replaying ``replay``: its pedestrians
    in variants with visual noise, else 0 (nothing reads the noise there; the context's draws
    come last, so the episode's other draws are the same either way)."""
    return replay.n_peds if replay is not None and variant.noise else 0


def context_slots(cfg: SimConfig) -> int:
    """The context bodies of each kind the scene of a run needs: none without context."""
    return CONTEXT_SLOTS if cfg.context_k else 0


class ContextBank:
    """M context tracks of each of N episodes (M grows to the largest replay loaded)."""

    # The replays (set by load), per episode [and step] and track, step before track so that
    # one step's gather, ``pos[rows, steps]``, reads contiguous memory; each episode's
    # pedestrians first, so that the driver's percept covers only the first Mp columns:
    kind: np.ndarray  # (N, M) int8, KIND_PED or KIND_VEH
    reach_x: np.ndarray  # (N, M) m, the broad phase's reach along x by the track's kind
    reach_y: np.ndarray  # (N, M) m, ... along y
    x: np.ndarray  # (N, T, M) m, _FAR where the track does not exist (the broad phase skips it)
    y: np.ndarray  # (N, T, M) m, as x
    pos: np.ndarray  # (N, T, Mp, 2) m, the pedestrian columns' positions (perception)
    vel: np.ndarray  # (N, T, Mp, 2) m/s
    heading: np.ndarray  # (N, T, M) rad, math convention
    valid: np.ndarray  # (N, T, Mp) bool: the pedestrian of that column exists at that step
    noise_z: np.ndarray  # (N, T, Mp, 2) the driver's observation noise (standard normals)
    belief_z: np.ndarray  # (N, Mp, 2) its initial velocity belief's (standard normals)
    # The driver's percept now, per episode and pedestrian column (slot_features[1:]):
    present: np.ndarray  # (N, Mp) bool: a context pedestrian exists now
    est_pos: np.ndarray  # (N, Mp, 2) m
    est_vel: np.ndarray  # (N, Mp, 2) m/s
    pos_var: np.ndarray  # (N, Mp, 2) m^2
    vel_var: np.ndarray  # (N, Mp, 2) (m/s)^2
    belief: BatchKalman  # (N * Mp * 2) one-axis beliefs, x and y of each track (Kalman variants)

    def __init__(self, n: int, variant: Variant, cfg: SimConfig, scene: CrossingScene) -> None:
        if scene.context_slots < 1:  # else nothing would ever collide with the replayed bodies
            raise ValueError("a run with context needs a scene with context bodies (context_slots(cfg))")
        self.n, self.k, self.variant, self.cfg, self.scene = n, cfg.context_k, variant, cfg, scene
        self.n_steps = cfg.max_steps + 1
        self.slot_features: list[Feature] = context_slot_features(variant, cfg.extent, 1)
        self.features: list[Feature] = context_features(variant, cfg.extent, self.k)  # the K slots
        self._low = np.array([f.low for f in self.slot_features])
        self._inv_span = 1.0 / np.array([f.high - f.low for f in self.slot_features])
        d = cfg.dims
        self._reach = contact_reach(d)  # (kind, axis) m
        self._eye_height = d.driver_eye_height
        self._rows, self._slot = np.arange(n), np.arange(self.k)
        self.collided = np.zeros(n, dtype=bool)  # latch: the vehicle hit a context body
        self.m = self.mp = 0
        self._allocate(0, 0)

    def _allocate(self, m: int, mp: int) -> None:
        """Storage for ``m`` tracks, ``mp`` of them perceived, per episode; what is loaded kept."""
        n, old_mp = self.n, self.mp
        for name, (shape, dtype) in _layout(n, self.n_steps, m, mp).items():
            a: np.ndarray = np.full(shape, _FAR) if name in ("x", "y") else np.zeros(shape, dtype)
            if self.m:  # the old arrays in the new ones' leading corner
                old = getattr(self, name)
                a[tuple(slice(0, k) for k in old.shape)] = old
            setattr(self, name, a)
        if self.variant.kalman:
            # Each track's x and y as two one-axis filters: the CV model never couples the axes,
            # so this is the two-axis filter's arithmetic, without broadcasting one sd over two.
            belief = BatchKalman(n * mp * 2, 1, self.cfg.dt, self.cfg.ped_accel_sd)
            if old_mp:
                for key, a in self.belief.state_dict().items():
                    full: np.ndarray = getattr(belief, key).reshape(n, mp, 2)
                    full[:, :old_mp] = a.reshape(n, old_mp, 2)
            self.belief = belief
        self.m, self.mp = m, mp

    def reserve(self, m: int, mp: int) -> None:
        """Storage for ``m`` tracks, ``mp`` of them pedestrians, at once (not grown replay by replay)."""
        if m > self.m or mp > self.mp:
            self._allocate(max(m, self.m), max(mp, self.mp))

    # --- reset ---------------------------------------------------------------------
    def load(self, i: int, replay: ContextReplay | None, d: EpisodeDraws, veh_x: float, veh_y: float,
             nu_veh: float) -> None:
        """Episode ``i`` replays ``replay`` (None: no context) with the context noise of ``d``;
        its percept at step 0 is set."""
        r = replay if replay is not None else ContextReplay.empty(self.n_steps)
        mt, n_ped, t = r.n_tracks, r.n_peds, min(r.n_steps, self.n_steps)
        if n_ped and self.variant.noise and (d.context_noise_z is None or d.context_belief_z is None
                                             or d.context_noise_z.shape != (self.n_steps, n_ped, 2)):
            raise ValueError(f"context of {n_ped} pedestrians needs draws from draw_episode(..., "
                             f"n_context_peds={n_ped})")
        if mt > self.m or n_ped > self.mp:
            self._allocate(max(mt, self.m), max(n_ped, self.mp))
        is_veh = r.kind != KIND_PED
        # The pedestrians first, in order (the canonical format already orders them so: no copy).
        ordered = not is_veh[:n_ped].any()
        cols: slice | np.ndarray = slice(None) if ordered else np.argsort(is_veh, kind="stable")
        kind = r.kind[cols]
        # What the copies below leave: steps after the replay, columns after its tracks.
        for a, fill, last in ((self.valid, False, n_ped), (self.x, _FAR, mt), (self.y, _FAR, mt)):
            a[i, t:], a[i, :t, last:] = fill, fill
        self.kind[i, :mt] = kind
        self.reach_x[i, :mt], self.reach_y[i, :mt] = self._reach[kind].T
        pos, valid = r.pos[:t, cols], r.valid[:t, cols]
        self.x[i, :t, :mt] = np.where(valid, pos[..., 0], _FAR)
        self.y[i, :t, :mt] = np.where(valid, pos[..., 1], _FAR)
        self.pos[i, :t, :n_ped], self.vel[i, :t, :n_ped] = pos[:, :n_ped], r.vel[:t, cols][:, :n_ped]
        self.heading[i, :t, :mt], self.valid[i, :t, :n_ped] = r.heading[:t, cols], valid[:, :n_ped]
        if n_ped and self.variant.noise:
            assert d.context_noise_z is not None and d.context_belief_z is not None  # checked above
            self.noise_z[i, :, :n_ped] = d.context_noise_z
            self.belief_z[i, :n_ped] = d.context_belief_z
        self.collided[i] = False
        self.present[i] = False
        row = np.array([i])
        self._perceive_rows(row, np.zeros(1, np.int64), np.array([veh_x]), np.array([veh_y]),
                            np.array([nu_veh]), restart=True)

    # --- collisions ------------------------------------------------------------------
    def collide(self, steps: np.ndarray, veh: VehState, live: np.ndarray) -> np.ndarray:
        """(N,) bool: the vehicle hits a context body at this step (``context_contacts``)."""
        if not self.m:
            return np.zeros(self.n, dtype=bool)
        x, y = self.x[self._rows, steps], self.y[self._rows, steps]  # (N, M) m, _FAR if absent
        return vehicle_hits(self.scene, veh, live, steps, self.kind, x, y, self.heading, self.reach_x,
                            self.reach_y)

    # --- perception -------------------------------------------------------------------
    def perceive(self, steps: np.ndarray, veh_x: np.ndarray, veh_y: np.ndarray, nu_veh: np.ndarray) -> None:
        """The driver's percept of every context pedestrian at this step."""
        if self.m:
            self._perceive_rows(self._rows, steps, veh_x, veh_y, nu_veh, restart=False)

    def _perceive_rows(self, rows: np.ndarray, steps: np.ndarray, veh_x: np.ndarray, veh_y: np.ndarray,
                       nu_veh: np.ndarray, restart: bool) -> None:
        """Truth, raw observation or Kalman belief of the tracks of ``rows`` at ``steps``;
        ``restart``: the episodes start (every present track's belief begins now). A step of
        every row rebinds the percept's arrays (no copy); a restart writes its rows."""
        if not self.mp:
            return
        v, mp = self.variant, self.mp
        pos = self.pos[rows, steps]  # (R, Mp, 2)
        present = self.valid[rows, steps]
        if not v.noise:
            self._set(rows, restart, present=present, est_pos=pos, est_vel=self.vel[rows, steps])
            return
        d = np.hypot(pos[..., 0] - veh_x[:, None], pos[..., 1] - veh_y[:, None])
        sd = np.maximum(position_noise_sd(pos[..., 1], d, self._eye_height, nu_veh[:, None]), _MIN_SD)
        z = pos + sd[..., None] * self.noise_z[rows, steps]
        if not v.kalman:  # noise only: the raw observation, its variance, the true velocity
            self._set(rows, restart, present=present, est_pos=z, est_vel=self.vel[rows, steps],
                      pos_var=np.repeat((sd * sd)[..., None], 2, axis=2))
            return
        b, vel_sd = self.belief, self.cfg.ped_speed_belief_sd
        if restart:  # one episode starts: every column's belief begins now (as the main
            # pedestrian's at reset); an absent one is started again when it appears
            i = int(rows[0])
            vel0 = self.vel[rows, steps] + vel_sd * self.belief_z[rows]  # m/s, around the truth
            b.reset_diagonal(slice(i * mp * 2, (i + 1) * mp * 2), z.reshape(-1, 1), vel0.reshape(-1, 1),
                             np.repeat(sd.reshape(-1), 2)[:, None] ** 2, np.full((mp * 2, 1), vel_sd**2))
        else:  # every row: one fused step of the whole bank, then the tracks that appear now
            b.predict_update(z.reshape(-1, 1), np.repeat(sd.reshape(-1), 2))
            new = present & ~self.present
            if any_true(new):
                ri, ti = np.nonzero(new)
                vel0 = self.vel[ri, steps[ri], ti] + vel_sd * self.belief_z[ri, ti]
                var0 = np.repeat((sd[ri, ti] ** 2)[:, None], 2, axis=1)  # m^2, the first observation's
                axes = ((ri * mp + ti) * 2)[:, None] + np.arange(2)  # (k, 2): the x and y filters
                b.reset_diagonal(axes.reshape(-1), z[ri, ti].reshape(-1, 1), vel0.reshape(-1, 1),
                                 var0.reshape(-1, 1), np.full((2 * len(ri), 1), vel_sd**2))
        self._set(rows, restart, present=present)
        shape = (self.n, mp, 2)  # the bank's arrays, viewed per episode and track (no copy)
        self.est_pos, self.est_vel = b.pos.reshape(shape), b.vel.reshape(shape)
        self.pos_var, self.vel_var = b.pos_var.reshape(shape), b.vel_var.reshape(shape)

    def _set(self, rows: np.ndarray, restart: bool, **values: np.ndarray) -> None:
        """The percept's arrays: rebound to ``values`` (every row), or their ``rows`` written."""
        for name, a in values.items():
            if restart:
                getattr(self, name)[rows] = a
            else:
                setattr(self, name, a)

    # --- observation --------------------------------------------------------------------
    def listed(self, veh_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, K) track indices of the nearest K perceived pedestrians ahead in the lane,
        nearest first (by the perceived x), and (N, K) bool: the slot holds one (else padding)."""
        g, dims = self.cfg.geometry, self.cfg.dims
        x, y = self.est_pos[..., 0], self.est_pos[..., 1]
        ok = self.present & zones.ahead_in_lane(x, y, veh_x[:, None], g, dims)
        gap = np.where(ok, veh_x[:, None] - dims.veh_length / 2 - x, np.inf)  # m, ahead of the front
        if self.mp < self.k:
            gap = np.concatenate([gap, np.full((self.n, self.k - self.mp), np.inf)], axis=1)
        order = np.argsort(gap, axis=1, kind="stable")[:, :self.k]
        listed = ok.sum(axis=1)  # the slots beyond are padding
        return np.minimum(order, max(self.mp - 1, 0)), self._slot < listed[:, None]

    def _listed_features(self, veh_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N K, F) the listed pedestrians' features in physical units, slot by slot as
        ``slot_features`` (the mask, then the percept; a padded slot holds anything), and the
        (N K, 1) mask."""
        idx, mask = self.listed(veh_x)
        m = mask.reshape(-1, 1)
        if not self.mp:
            return np.concatenate([m, np.zeros((len(m), len(self.slot_features) - 1))], axis=1), m
        flat = (idx + self._rows[:, None] * self.mp).reshape(-1)  # (N K,) into (N Mp)
        cols = (self.est_pos, self.est_vel) + ((self.pos_var, self.vel_var) if self.variant.noise else ())
        return np.concatenate([m] + [np.take(a.reshape(-1, 2), flat, axis=0) for a in cols], axis=1), m

    def raw(self, veh_x: np.ndarray) -> np.ndarray:
        """(N, K, F) the listed pedestrians' features in physical units, as ``slot_features``
        (the mask 1, then the features; a padded slot holds each feature's low end, which
        normalises to 0)."""
        feats, m = self._listed_features(veh_x)
        return np.where(m, feats, self._low).reshape(self.n, self.k, -1)

    def observe(self, veh_x: np.ndarray) -> np.ndarray:
        """(N, K * F) normalised to [0, 1], slot by slot (``context_features``' order); a padded
        slot is all 0 (the normalised ``raw``)."""
        feats, m = self._listed_features(veh_x)
        return (clip((feats - self._low) * self._inv_span, ZERO, ONE) * m).reshape(self.n, -1)

    # --- checkpoints -----------------------------------------------------------------
    _STATE = (*_layout(0, 0, 0, 0), "collided")

    def state_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"m": self.m, "mp": self.mp, "arrays": get_arrays(self, self._STATE)}
        if self.variant.kalman:
            out["belief"] = self.belief.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.m = self.mp = 0  # fresh storage of the saved size (set_arrays checks the shapes)
        self._allocate(int(state["m"]), int(state["mp"]))
        set_arrays(self, self._STATE, state["arrays"], "ContextBank")
        if self.variant.kalman:
            self.belief.load_state_dict(state["belief"])
