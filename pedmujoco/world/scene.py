"""The MuJoCo crossing scene: build it from the site geometry, and read/write it by name.

Why MuJoCo at all for two kinematic bodies: its contact detection decides collisions
(capsule vs box, exact), and its renderer gives the agents' egocentric views. The
environment never calls ``mj_step``: it writes both free joints' ``qpos`` and runs
``mj_kinematics`` + ``mj_collision`` (docs/design.md "Contacts": mocap-mocap contacts are
dropped by MuJoCo, free joints are not). Nothing outside this module indexes
``qpos`` by number.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from pedmujoco.tools.numeric import any_true, const
from pedmujoco.world.context import KIND_PED, KIND_VEH
from pedmujoco.world.geometry import AgentDims, SiteGeometry

_KERB_WIDTH = 0.2  # m, across the road
_KERB_HEIGHT = 0.15  # m
_LINE_WIDTH = 0.1  # m, painted lane edge
_BROADPHASE_MARGIN = 0.5  # m, added to the bodies' half extents before asking MuJoCo
CONTEXT_CONTYPE, CONTEXT_CONAFFINITY = 4, 2
"""Context bodies touch the vehicle (contype 2) only: not the pedestrian (contype 1,
conaffinity 2), not each other, not the scenery (MuJoCo's contype/conaffinity bit test)."""
CONTEXT_RGBA = {KIND_PED: (0.1, 0.75, 0.75, 1.0), KIND_VEH: (0.55, 0.45, 0.7, 1.0)}
"""Context pedestrians cyan, context vehicles grey-violet: apart from the agents' yellow and blue
(the rendered views and the rerun recording use these, docs/views.md "Context road users")."""
_PARKED = (1000.0, 1000.0, -50.0)  # m: where unused context bodies wait, out of every view, ...
_PARKED_STEP = 10.0  # m: ... 10 m apart along x, so MuJoCo's broad phase pairs none of them


def _parked_qpos(kind: int, slot: int) -> np.ndarray:
    """The free joint's qpos (position, unit quaternion) of a parked context slot."""
    x, y, z = _PARKED
    return np.array([x + _PARKED_STEP * (2 * slot + kind), y, z, 1.0, 0.0, 0.0, 0.0])


def scene_xml_path() -> Path:
    """Path of ``crossing.xml``: from the installed package, else from the source tree."""
    try:
        p = Path(str(resources.files("pedmujoco.assets") / "xml" / "crossing.xml"))
        if p.is_file():
            return p
    except ModuleNotFoundError:
        pass
    p = Path(__file__).resolve().parents[2] / "assets" / "xml" / "crossing.xml"
    if not p.is_file():
        raise FileNotFoundError(f"crossing.xml not found (looked in the package and at {p})")
    return p


def build_spec(
    geometry: SiteGeometry | None = None, dims: AgentDims | None = None, stripes: bool = True,
    context_slots: int = 0,
) -> mujoco.MjSpec:
    """Load the MJCF and rewrite every dimension from ``geometry`` and ``dims``. ``stripes``
    False: a plain road without zebra stripes (``SimConfig.right_of_way == "none"``); the
    stripes have no contacts, so only the picture changes. ``context_slots``: that many
    replayed pedestrian bodies and as many vehicle bodies (``add_context_slots``); 0, the
    scene of a run without context, is the MJCF's scene alone."""
    g = geometry or SiteGeometry()
    a = dims or AgentDims()
    spec = mujoco.MjSpec.from_file(str(scene_xml_path()))
    half_len = g.road_length / 2
    road_half_w = (g.kerb_far_y - g.kerb_near_y) / 2
    road_mid = (g.kerb_far_y + g.kerb_near_y) / 2

    def box(name: str, y: float, half_w: float, half_h: float, z: float) -> None:
        geom = spec.geom(name)
        geom.size = [half_len, half_w, half_h]
        geom.pos = [0.0, y, z]

    spec.geom("ground").size = [half_len + g.pavement_width, half_len + g.pavement_width, 0.1]
    box("road", road_mid, road_half_w, 0.005, -0.005)
    box("lane_edge_near", g.lane_near_y, _LINE_WIDTH / 2, 0.001, 0.001)
    box("lane_edge_far", g.lane_far_y, _LINE_WIDTH / 2, 0.001, 0.001)
    box("kerb_near", g.kerb_near_y - _KERB_WIDTH / 2, _KERB_WIDTH / 2, _KERB_HEIGHT / 2,
        _KERB_HEIGHT / 2)
    box("kerb_far", g.kerb_far_y + _KERB_WIDTH / 2, _KERB_WIDTH / 2, _KERB_HEIGHT / 2,
        _KERB_HEIGHT / 2)
    box("pavement_near", g.kerb_near_y - _KERB_WIDTH - g.pavement_width / 2,
        g.pavement_width / 2, _KERB_HEIGHT / 2, _KERB_HEIGHT / 2)
    box("pavement_far", g.kerb_far_y + _KERB_WIDTH + g.pavement_width / 2,
        g.pavement_width / 2, _KERB_HEIGHT / 2, _KERB_HEIGHT / 2)

    # Zebra stripes: bars parallel to the traffic, alternating across the road.
    template = spec.geom("zebra_stripe_0")
    material = template.material
    for geom in [gm for gm in spec.geoms if gm.name.startswith("zebra_stripe_")]:
        spec.delete(geom)
    n_stripes = max(1, int((g.kerb_far_y - g.kerb_near_y) // (2 * g.stripe_width))) if stripes else 0
    world = spec.worldbody
    for i in range(n_stripes):
        y = g.kerb_near_y + (2 * i + 0.5) * g.stripe_width + g.stripe_width / 2
        world.add_geom(
            name=f"zebra_stripe_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[g.crossing_width / 2, g.stripe_width / 2, 0.002], pos=[0.0, y, 0.002],
            contype=0, conaffinity=0, material=material,
        )

    ped = spec.geom("pedestrian_body")
    ped.size = [a.ped_radius, a.ped_height / 2 - a.ped_radius, 0.0]
    ped.pos = [0.0, 0.0, a.ped_height / 2]
    spec.body("pedestrian_head").pos = [0.0, 0.0, a.ped_eye_height]
    eye_fwd = a.ped_radius + 0.05
    spec.camera("pedestrian_eye").pos = [0.0, eye_fwd, 0.0]
    spec.site("pedestrian_gaze").pos = [0.0, eye_fwd, 0.0]
    spec.geom("pedestrian_nose").pos = [0.0, a.ped_radius - 0.03, 0.0]

    veh = spec.geom("vehicle_body")
    veh.size = [a.veh_length / 2, a.veh_width / 2, a.veh_height / 2]
    veh.pos = [0.0, 0.0, a.veh_height / 2]
    spec.site("vehicle_front").pos = [-a.veh_length / 2, 0.0, a.veh_height / 3]
    spec.camera("driver_eye").pos = [-a.veh_length / 2 - 0.05, 0.0, a.driver_eye_height]
    add_context_slots(spec, a, context_slots)
    return spec


def add_context_slots(spec: mujoco.MjSpec, a: AgentDims, n: int) -> None:
    """``n`` pedestrian capsules ``context_ped_<j>`` and ``n`` vehicle boxes ``context_veh_<j>``,
    the agents' shapes, each on a free joint whose ``qpos`` is written (kinematic exactly as
    the agents are, not mocap: docs/design.md "Contacts"). Parked out of view until a
    collision test places them."""
    mat = tuple(spec.add_material(name=f"mat_context_{k}", rgba=list(CONTEXT_RGBA[c])).name
                for k, c in (("pedestrian", KIND_PED), ("vehicle", KIND_VEH))) if n else ("", "")
    for j in range(n):
        for kind, gtype, size, z in (
                ("ped", mujoco.mjtGeom.mjGEOM_CAPSULE, [a.ped_radius, a.ped_height / 2 - a.ped_radius, 0.0],
                 a.ped_height / 2),
                ("veh", mujoco.mjtGeom.mjGEOM_BOX, [a.veh_length / 2, a.veh_width / 2, a.veh_height / 2],
                 a.veh_height / 2)):
            body = spec.worldbody.add_body(name=f"context_{kind}_{j}",
                                           pos=list(_parked_qpos(kind == "veh", j)[:3]))
            body.add_freejoint(name=f"context_{kind}_{j}_root")
            body.add_geom(name=f"context_{kind}_{j}_body", type=gtype, size=size, pos=[0.0, 0.0, z],
                          contype=CONTEXT_CONTYPE, conaffinity=CONTEXT_CONAFFINITY,
                          material=mat[kind == "veh"], mass=70.0 if kind == "ped" else 1500.0)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


class CrossingScene:
    """Compiled scene plus named accessors (dm_control style): positions in, contacts out.

    Heading convention: from +y, positive towards +x; MuJoCo yaw = -heading.
    """

    def __init__(self, geometry: SiteGeometry | None = None, dims: AgentDims | None = None,
                 stripes: bool = True, context_slots: int = 0):
        self.geometry = geometry or SiteGeometry()
        self.dims = dims or AgentDims()
        self.context_slots = int(context_slots)
        self.spec = build_spec(self.geometry, self.dims, stripes, self.context_slots)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        self._ped_adr = int(m.jnt_qposadr[jid("pedestrian_root")])
        self._gaze_adr = int(m.jnt_qposadr[jid("gaze_yaw")])
        self._veh_adr = int(m.jnt_qposadr[jid("vehicle_root")])
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        self.ped_geom = gid("pedestrian_body")
        self.veh_geom = gid("vehicle_body")
        # Per kind (KIND_PED, KIND_VEH): each context slot's qpos address and geom id.
        self._ctx_adr = [[int(m.jnt_qposadr[jid(f"context_{k}_{j}_root")]) for j in range(self.context_slots)]
                         for k in ("ped", "veh")]
        self._ctx_geom = [[gid(f"context_{k}_{j}_body") for j in range(self.context_slots)]
                          for k in ("ped", "veh")]
        self._parked = [[_parked_qpos(k, j) for j in range(self.context_slots)] for k in (KIND_PED, KIND_VEH)]
        # Broad phase: only ask MuJoCo when the bodies' padded footprints overlap.
        self._reach_x = const(self.dims.veh_length / 2 + self.dims.ped_radius + _BROADPHASE_MARGIN)
        self._reach_y = const(self.dims.veh_width / 2 + self.dims.ped_radius + _BROADPHASE_MARGIN)
        self.set_pedestrian(0.0, -5.0, 0.0)
        self.set_vehicle(20.0, 0.0)
        mujoco.mj_kinematics(self.model, self.data)

    # --- writers -------------------------------------------------------------------
    def set_pedestrian(self, x: float, y: float, heading: float, gaze: float = 0.0) -> None:
        """Place the pedestrian (m) facing ``heading`` (rad) with gaze ``gaze`` (rad, rel. body)."""
        q = self.data.qpos
        a = self._ped_adr
        q[a : a + 3] = (x, y, 0.0)
        q[a + 3 : a + 7] = _yaw_quat(-heading)
        q[self._gaze_adr] = -gaze

    def set_vehicle(self, x: float, y: float = 0.0) -> None:
        """Place the vehicle centre at (x, y) m, facing -x."""
        q = self.data.qpos
        a = self._veh_adr
        q[a : a + 3] = (x, y, 0.0)
        q[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)

    # --- readers -------------------------------------------------------------------
    def pedestrian_position(self) -> np.ndarray:
        """(x, y) of the pedestrian, m."""
        return np.array(self.data.qpos[self._ped_adr : self._ped_adr + 2])

    def vehicle_position(self) -> np.ndarray:
        """(x, y) of the vehicle centre, m."""
        return np.array(self.data.qpos[self._veh_adr : self._veh_adr + 2])

    def forward(self) -> None:
        """Recompute poses (and contacts) from qpos."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)

    def agents_in_contact(self) -> bool:
        """True if MuJoCo reports a contact between the pedestrian and the vehicle bodies."""
        self.forward()
        d = self.data
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            if {g1, g2} == {self.ped_geom, self.veh_geom} and d.contact.dist[i] <= 0.0:
                return True
        return False

    def collides(
        self, ped_x: np.ndarray, ped_y: np.ndarray, veh_x: np.ndarray, veh_y: np.ndarray
    ) -> np.ndarray:
        """Batched collision test: bool array, one per environment.

        A cheap numpy broad phase keeps MuJoCo's narrow phase (the decision) for the
        few environments where the bodies are close.
        """
        args = (ped_x, ped_y, veh_x, veh_y)
        shapes = {getattr(a, "shape", None) for a in args}
        if len(shapes) != 1 or None in shapes:  # scalars, lists or mixed shapes
            ped_x, ped_y, veh_x, veh_y = np.broadcast_arrays(*(np.asarray(a, float) for a in args))
        out = np.zeros(ped_x.shape, dtype=bool)
        near = (np.abs(ped_x - veh_x) < self._reach_x) & (np.abs(ped_y - veh_y) < self._reach_y)
        if not any_true(near):  # the common case: the bodies are metres apart
            return out
        for i in np.flatnonzero(near):
            self.set_pedestrian(float(ped_x.flat[i]), float(ped_y.flat[i]), 0.0)
            self.set_vehicle(float(veh_x.flat[i]), float(veh_y.flat[i]))
            out.flat[i] = self.agents_in_contact()
        return out

    # --- context road users (docs/environment.md "Context road users") ------------------
    def _place_context(self, kind: int, slot: int, x: float, y: float, yaw: float) -> None:
        """Put context slot ``slot`` of ``kind`` at (x, y) m with MuJoCo yaw ``yaw`` (rad)."""
        a = self._ctx_adr[kind][slot]
        self.data.qpos[a : a + 3] = (x, y, 0.0)
        self.data.qpos[a + 3 : a + 7] = _yaw_quat(yaw)

    def park_context(self, slots: list[tuple[int, int]] | None = None) -> None:
        """Context slots ``(kind, slot)`` (default: every one) back out of view."""
        todo = slots if slots is not None else [(k, j) for k in (KIND_PED, KIND_VEH)
                                                for j in range(self.context_slots)]
        for kind, slot in todo:
            a = self._ctx_adr[kind][slot]
            self.data.qpos[a : a + 7] = self._parked[kind][slot]

    def show_context(self, kind: np.ndarray, pos: np.ndarray, heading: np.ndarray, valid: np.ndarray) -> None:
        """Pose tracks (kinds (M,), positions (M, 2) m, math headings (M,) rad) for a picture:
        the j-th track of a kind in that kind's slot j (the same body at every step), those
        not ``valid`` parked out of view. Needs ``context_slots`` >= the tracks of each kind."""
        for k in (KIND_PED, KIND_VEH):
            for slot, i in enumerate(np.flatnonzero(kind == k)):
                if valid[i]:
                    self._place_context(k, slot, float(pos[i, 0]), float(pos[i, 1]), float(heading[i]))
                else:
                    self.park_context([(k, slot)])

    def context_contacts(self, veh_x: float, veh_y: float, kind: np.ndarray, x: np.ndarray,
                         y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """(k,) bool: which of k context bodies (kind codes, positions m, math headings rad)
        MuJoCo finds touching the vehicle at (veh_x, veh_y); at most ``context_slots`` of
        each kind per ``mj_collision``, the rest in further rounds."""
        out = np.zeros(len(kind), dtype=bool)
        n = self.context_slots
        if not n or not len(kind):
            return out
        self.set_vehicle(veh_x, veh_y)
        by_kind = (np.flatnonzero(kind == KIND_PED), np.flatnonzero(kind == KIND_VEH))
        for first in range(0, max(map(len, by_kind)), n):
            placed: dict[int, int] = {}  # geom id -> index into the arguments
            used: list[tuple[int, int]] = []
            for k, rows in enumerate(by_kind):
                for slot, i in enumerate(rows[first:first + n]):
                    self._place_context(k, slot, float(x[i]), float(y[i]), float(heading[i]))
                    placed[self._ctx_geom[k][slot]] = int(i)
                    used.append((k, slot))
            self.forward()
            d = self.data
            for c in range(d.ncon):
                g1, g2 = int(d.contact.geom1[c]), int(d.contact.geom2[c])
                other = g2 if g1 == self.veh_geom else g1 if g2 == self.veh_geom else -1
                if other in placed and d.contact.dist[c] <= 0.0:
                    out[placed[other]] = True
            self.park_context(used)
        return out
