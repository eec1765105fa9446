"""Behavioural-cloning samples from canonical pairs: NC observation features and the
NC actions that reproduce the observed state sequence (docs/bc.md, "Action inversion").

The NC transition (``pedmujoco.sim.batch.BatchSim`` with variant NC) from sample k to k+1 is

- pedestrian: ``speed_{k+1} = v_k`` (set at once, clipped to [0, 2.5] m/s),
  ``heading_{k+1} = wrap(heading_k + dtheta_k)`` (dtheta clipped to +-30 deg), then
  the position moves ``v_k * dt`` along the new heading;
- vehicle: ``accel_{k+1} = a_k`` (no low-pass), ``(x, v)`` integrated by
  ``pedmujoco.humans.driver.integrate_vehicle`` (constant acceleration, no reversing), so
  ``veh_speed_{k+1} = max(veh_speed_k + a_k * dt, 0)``.

Inverting it on the data's state columns gives, for k = 0 .. n-2,

    v_k      = ped_speed[k+1]
    dtheta_k = wrap(ped_heading[k+1] - ped_heading[k])
    a_k      = (veh_speed[k+1] - veh_speed[k]) / dt

each clipped to the env's action Box (the simulator would clip it anyway). Replayed
through the NC simulator from the pair's start these actions reproduce the observed
speeds and headings exactly (up to the clipping); positions then follow from the NC
kinematics, so their mismatch with the observed positions measures how far the data's
speed/heading columns are from its positions ("replay error" in the report).

Features are the NC observation features (``pedestrian_features(NC)``,
``vehicle_features(NC)``) computed from the true state at k, exactly as
``BatchSim.observe`` builds them with perfect perception: the vehicle's own
``veh_accel`` at k is the acceleration applied over the previous interval,
``(veh_speed[k] - veh_speed[k-1]) / dt``; at k = 0 it is ``Pair.veh_accel[0]``, the value
the evaluator starts the simulator with. Features pass through the env's
normalisation (clipping to its Box) and back, so training inputs are exactly what the
policy sees in the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from data.canonical.load import InteractionSet, Pair
from pedmujoco.sim.batch import ActionBounds, SimConfig
from pedmujoco.sim.batch import action_bounds as sim_action_bounds
from pedmujoco.task.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.task.variants import VARIANTS, get_variant

NC = VARIANTS["NC"]
PED_FEATURES: tuple[str, ...] = tuple(f.name for f in pedestrian_features(NC))
VEH_FEATURES: tuple[str, ...] = tuple(f.name for f in vehicle_features(NC))
PED_ACTIONS: tuple[str, ...] = ("ped_speed_cmd", "ped_turn")  # m/s, rad per step
VEH_ACTIONS: tuple[str, ...] = ("veh_accel_cmd",)  # m/s^2
MIN_PAIRS = 2
_DT_TOL = 1e-6  # s


class BCSamples(NamedTuple):
    """Supervised samples of one or more pairs, raw physical units, one row per (pair, k)."""

    ped_x: np.ndarray  # (M, 7) features in PED_FEATURES order
    ped_y: np.ndarray  # (M, 2) actions: speed (m/s), heading change (rad)
    veh_x: np.ndarray  # (M, 9) features in VEH_FEATURES order
    veh_y: np.ndarray  # (M, 1) action: acceleration (m/s^2)
    pair_index: np.ndarray  # (M,) index of the pair each row comes from
    step: np.ndarray  # (M,) k within the pair
    clipped_fraction: dict[str, float]  # per action, share of rows clipped to the Box


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi), as the simulator wraps the heading."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def validate_set(s: InteractionSet, where: str = "data set", min_pairs: int = MIN_PAIRS) -> float:
    """Check what BC needs from a set and return its dt (s): at least ``min_pairs``
    pairs, every pair at the set's dt with a uniform time grid and >= 2 samples."""
    if len(s.pairs) < min_pairs:
        raise ValueError(
            f"{where}: {len(s.pairs)} pair(s); behavioural cloning needs at least {min_pairs} "
            "(one pair cannot be split and gives a degenerate feature scaling)"
        )
    dt = float(s.dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"{where}: dt must be a positive number of seconds, got {s.dt!r}")
    for p in s.pairs:
        if abs(float(p.dt) - dt) > _DT_TOL:
            raise ValueError(
                f"{where}: pair {p.pair_id!r} has dt {p.dt} s but the set has dt {dt} s; "
                "every pair must be sampled at the same control step"
            )
        if len(p) < 2:
            raise ValueError(f"{where}: pair {p.pair_id!r} has {len(p)} sample(s); need >= 2")
        steps = np.diff(p.t)
        bad = np.flatnonzero(np.abs(steps - dt) > 1e-3 * dt + _DT_TOL)
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"{where}: pair {p.pair_id!r}: time step {steps[k]:.6f} s between samples {k} and "
                f"{k + 1} != dt {dt} s (inconsistent dt)"
            )
    return dt


def pair_features(p: Pair) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Raw NC observation features of every sample of ``p`` (dicts of (n,) arrays)."""
    dt = float(p.dt)
    veh_accel = np.empty(len(p))
    veh_accel[0] = p.veh_accel[0]
    veh_accel[1:] = np.diff(p.veh_speed) / dt
    ped = {
        "t": p.t - p.t[0],
        "ped_x": p.ped_x,
        "ped_y": p.ped_y,
        "ped_speed": p.ped_speed,
        "ped_heading": wrap_angle(p.ped_heading),
        "veh_x_est": p.veh_x,
        "veh_speed_est": p.veh_speed,
    }
    veh = {
        "t": p.t - p.t[0],
        "veh_x": p.veh_x,
        "veh_speed": p.veh_speed,
        "veh_accel": veh_accel,
        "ped_x_est": p.ped_x,
        "ped_y_est": p.ped_y,
        "ped_vx_est": p.ped_speed * np.sin(p.ped_heading),
        "ped_vy_est": p.ped_speed * np.cos(p.ped_heading),
        "ped_heading": wrap_angle(p.ped_heading),
    }
    return ped, veh


def invert_actions(p: Pair) -> tuple[np.ndarray, np.ndarray]:
    """Unclipped NC actions between consecutive samples: (n-1, 2) pedestrian
    (speed m/s, heading change rad), (n-1, 1) vehicle (acceleration m/s^2)."""
    v = p.ped_speed[1:]
    turn = wrap_angle(np.diff(p.ped_heading))
    a = np.diff(p.veh_speed) / float(p.dt)
    return np.stack([v, turn], axis=1), a[:, None]


def action_bounds(cfg: SimConfig) -> ActionBounds:
    """(ped_low, ped_high, veh_low, veh_high) of the NC action Box, physical units."""
    return sim_action_bounds(get_variant("NC"), cfg)


def build_samples(s: InteractionSet, pairs: Sequence[int] | None = None,
                  cfg: SimConfig | None = None, where: str = "data set") -> BCSamples:
    """Features at k and inverted actions k -> k+1 for k = 0 .. n-2 of every selected pair.

    The last sample of a pair has no successor, so it gives no row.
    """
    validate_set(s, where, min_pairs=1 if pairs is not None else MIN_PAIRS)
    cfg = cfg or SimConfig(dt=float(s.dt))
    idx = list(range(len(s.pairs))) if pairs is None else list(pairs)
    ped_norm = Normaliser(pedestrian_features(NC))
    veh_norm = Normaliser(vehicle_features(NC))
    plo, phi, vlo, vhi = action_bounds(cfg)
    px, py, vx, vy, pi_, st = [], [], [], [], [], []
    for i in idx:
        p = s.pairs[i]
        fp, fv = pair_features(p)
        # Through the env's normalisation and back: the policy's inputs at run time.
        px.append(ped_norm.denormalise(ped_norm(fp))[:-1])
        vx.append(veh_norm.denormalise(veh_norm(fv))[:-1])
        ap, av = invert_actions(p)
        py.append(ap)
        vy.append(av)
        pi_.append(np.full(len(p) - 1, i))
        st.append(np.arange(len(p) - 1))
    ped_y, veh_y = np.concatenate(py), np.concatenate(vy)
    clipped = {
        PED_ACTIONS[0]: float(np.mean((ped_y[:, 0] < plo[0]) | (ped_y[:, 0] > phi[0]))),
        PED_ACTIONS[1]: float(np.mean((ped_y[:, 1] < plo[1]) | (ped_y[:, 1] > phi[1]))),
        VEH_ACTIONS[0]: float(np.mean((veh_y[:, 0] < vlo[0]) | (veh_y[:, 0] > vhi[0]))),
    }
    return BCSamples(
        ped_x=np.concatenate(px), ped_y=np.clip(ped_y, plo, phi),
        veh_x=np.concatenate(vx), veh_y=np.clip(veh_y, vlo, vhi),
        pair_index=np.concatenate(pi_), step=np.concatenate(st), clipped_fraction=clipped,
    )
