"""Scripted partners: rule-based agents behind the ``JointPolicy`` protocol.

Why: a single-agent env (:mod:`pedmujoco.envs.wrappers`) needs a fixed partner, and a
learned one is not always wanted (a baseline, a test, a user without a trained run).
Each class here acts from the agent's own normalised observation, denormalised
with the variant's feature table, so a scripted driver reacts to the pedestrian it
*perceives* (the noisy belief in visual variants), exactly as a learned driver would.
Each returns both agents' actions, as every JointPolicy does; the side it does not
script is a standing pedestrian (``[0, 0(, 0)]``) or a vehicle keeping its speed
(``[0]``), so any of them is also a complete, if dull, joint policy.

- :class:`ConstantSpeed` (``"constant"``): the pedestrian walks on at a fixed speed
  without turning; the vehicle keeps its speed (target acceleration 0).
- :class:`CrossingPedestrian` (``"straight"``): walks to the zebra and straight
  across it (heading +y) at a fixed speed, looking ahead.
- :class:`YieldingDriver` (``"idm"``): the Intelligent Driver Model (Treiber et al.
  2000) towards a desired speed, with a standing obstacle at a stop line before the
  zebra while the perceived pedestrian is on or near the crossing
  (:func:`pedmujoco.world.zones.ped_near_crossing`, the same predicate the non-yield
  penalty uses), so it slows to a stop before the zebra and drives on once the
  pedestrian has crossed.
"""

from __future__ import annotations

import math

import numpy as np

from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.task.variants import Variant, get_variant
from pedmujoco.world import zones

STOP_MARGIN = 1.0  # m, the stop line lies this far before the zebra's near edge (x = +Z/2)
ZEBRA_AIM_INSET = 0.5  # m, CrossingPedestrian aims this far inside the zebra's edge along x


class _Scripted:
    """Shared set-up: the variant, dt, the feature tables and the idle actions."""

    def __init__(self, variant: str | Variant, config: SimConfig | None) -> None:
        self.variant = get_variant(variant)
        self.config = config or SimConfig()
        self.dt = self.config.dt  # s
        self._ped_norm = Normaliser(pedestrian_features(self.variant, self.config.extent))
        self._veh_norm = Normaliser(vehicle_features(self.variant, self.config.extent))
        self._ped_dim = 3 if self.variant.acuity else 2

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
            ) -> tuple[np.ndarray, np.ndarray]:
        """(N, k_ped), (N, k_veh) normalised observations -> (N, a_ped), (N, 1) physical actions."""
        raise NotImplementedError

    def _features(self, norm: Normaliser, obs: np.ndarray, who: str) -> dict[str, np.ndarray]:
        """Physical features by name from (N, k) normalised observations."""
        obs = np.asarray(obs, dtype=float)
        if obs.ndim != 2 or obs.shape[1] != len(norm.names):
            raise ValueError(f"{type(self).__name__}: {who} observations must have shape "
                             f"(N, {len(norm.names)}) for variant {self.variant.name}, got {obs.shape}")
        raw = norm.denormalise(obs)
        return {name: raw[:, i] for i, name in enumerate(norm.names)}

    def _stand(self, n: int) -> np.ndarray:
        return np.zeros((n, self._ped_dim))

    def _keep_speed(self, n: int) -> np.ndarray:
        return np.zeros((n, 1))


class ConstantSpeed(_Scripted):
    """Pedestrian: ``ped_speed`` (m/s), no turn, gaze ahead. Vehicle: ``veh_accel`` (m/s^2)."""

    def __init__(self, variant: str | Variant, config: SimConfig | None = None,
                 ped_speed: float = 1.3, veh_accel: float = 0.0) -> None:
        super().__init__(variant, config)
        self.ped_speed = float(ped_speed)  # m/s
        self.veh_accel = float(veh_accel)  # m/s^2

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
            ) -> tuple[np.ndarray, np.ndarray]:
        ped = self._stand(len(obs_ped))
        ped[:, 0] = self.ped_speed
        return ped, np.full((len(obs_veh), 1), self.veh_accel)


class CrossingPedestrian(_Scripted):
    """Walks at ``speed`` (m/s) to the zebra, then straight across it; the vehicle keeps speed.

    Behind the near kerb and outside the zebra along x, it heads for the kerb point
    ``ZEBRA_AIM_INSET`` inside the zebra's edge; otherwise straight across (+y). The
    heading change per decision is clipped to the action range (ballistic gait turns
    only at step onsets, as for any pedestrian policy).
    """

    def __init__(self, variant: str | Variant, config: SimConfig | None = None,
                 speed: float = 1.3) -> None:
        super().__init__(variant, config)
        self.speed = float(speed)  # m/s

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
            ) -> tuple[np.ndarray, np.ndarray]:
        f = self._features(self._ped_norm, obs_ped, "pedestrian")
        g = self.config.geometry
        x, y, heading = f["ped_x"], f["ped_y"], f["ped_heading"]
        half = max(g.crossing_width / 2 - ZEBRA_AIM_INSET, 0.0)
        aim_x = np.clip(x, -half, half)
        before_kerb = (y < g.kerb_near_y) & (np.abs(x) > half)
        # Heading from +y towards +x (docs/design.md "Frame"): atan2(dx, dy).
        want = np.where(before_kerb, np.arctan2(aim_x - x, g.kerb_near_y - y), 0.0)
        turn = (want - heading + math.pi) % (2 * math.pi) - math.pi
        lim = self.config.ped_turn_max
        ped = self._stand(len(obs_ped))
        ped[:, 0] = self.speed
        ped[:, 1] = np.clip(turn, -lim, lim)
        return ped, self._keep_speed(len(obs_veh))


class YieldingDriver(_Scripted):
    """IDM driver that stops before the zebra for a pedestrian on or near it.

    a = a_max [1 - (v / v0)^4 - (s* / s)^2], s* = s0 + v T + v^2 / (2 sqrt(a_max b)),
    with the gap ``s`` from the vehicle's front to the stop line (``STOP_MARGIN``
    before the zebra) while the perceived pedestrian is near the crossing
    (the interaction term is off otherwise, and once the front has passed the line),
    clipped to the action range. The pedestrian side stands still.

    Args:
        desired_speed: v0, m/s (10 m/s = 36 km/h, inside the training start range 4-13).
        max_accel: a_max, m/s^2. comfortable_decel: b, m/s^2. time_headway: T, s.
        min_gap: s0, m, the standstill distance kept to the stop line.
    """

    def __init__(self, variant: str | Variant, config: SimConfig | None = None,
                 desired_speed: float = 10.0, max_accel: float = 1.5, comfortable_decel: float = 2.0,
                 time_headway: float = 1.0, min_gap: float = 0.5) -> None:
        super().__init__(variant, config)
        for name, v in (("desired_speed", desired_speed), ("max_accel", max_accel),
                        ("comfortable_decel", comfortable_decel)):
            if not v > 0:
                raise ValueError(f"YieldingDriver: {name} must be > 0, got {v!r}")
        if not (time_headway >= 0 and min_gap >= 0):
            raise ValueError("YieldingDriver: time_headway and min_gap must be >= 0")
        self.v0, self.a_max, self.b = float(desired_speed), float(max_accel), float(comfortable_decel)
        self.T, self.s0 = float(time_headway), float(min_gap)

    def stop_line_x(self) -> float:
        """x (m) of the stop line: the vehicle, coming from +x, keeps its front above it."""
        return self.config.geometry.crossing_width / 2 + STOP_MARGIN

    def accel(self, veh_x: np.ndarray, veh_speed: np.ndarray, ped_x: np.ndarray,
              ped_y: np.ndarray) -> np.ndarray:
        """Target acceleration (m/s^2) from the vehicle's state and the perceived pedestrian."""
        cfg = self.config
        v = np.maximum(veh_speed, 0.0)
        free = 1.0 - (v / self.v0) ** 4
        front = veh_x - cfg.dims.veh_length / 2
        gap = front - self.stop_line_x()  # m, > 0 before the line
        yield_to = zones.ped_near_crossing(ped_x, ped_y, cfg.geometry) & (gap > 0.0)
        s_star = self.s0 + v * self.T + v * v / (2.0 * math.sqrt(self.a_max * self.b))
        interaction = np.where(yield_to, (s_star / np.maximum(gap, 1e-3)) ** 2, 0.0)
        a = self.a_max * (free - interaction)
        return np.clip(a, cfg.veh_accel_min, cfg.veh_accel_max)

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray, deterministic: bool = True
            ) -> tuple[np.ndarray, np.ndarray]:
        f = self._features(self._veh_norm, obs_veh, "vehicle")
        a = self.accel(f["veh_x"], f["veh_speed"], f["ped_x_est"], f["ped_y_est"])
        return self._stand(len(obs_ped)), a[:, None]


SCRIPTED = {"constant": ConstantSpeed, "straight": CrossingPedestrian, "idm": YieldingDriver}
"""Scripted partners by name (``single_agent(..., partner="idm")``)."""


def scripted_partner(name: str, variant: str | Variant, config: SimConfig | None = None
                     ) -> _Scripted:
    """A scripted partner by name, with its default settings."""
    try:
        cls = SCRIPTED[name]
    except KeyError:
        raise ValueError(f"unknown scripted partner {name!r}; known: {', '.join(SCRIPTED)}") from None
    return cls(variant, config)
