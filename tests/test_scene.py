"""The MJCF scene: it compiles, everything is named, kinematic motion is clean, contacts are exact."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pedmujoco.world.geometry import AgentDims, SiteGeometry
from pedmujoco.world.scene import CrossingScene, scene_xml_path

OBJS = {
    "body": (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
    "site": (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
    "camera": (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
}


def test_raw_xml_compiles_and_has_the_three_cameras() -> None:
    m = mujoco.MjModel.from_xml_path(str(scene_xml_path()))
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)}
    assert names == {"top_view", "pedestrian_eye", "driver_eye"}


@pytest.mark.parametrize("kind", list(OBJS))
def test_every_element_is_named(kind: str) -> None:
    m = CrossingScene().model
    obj, count = OBJS[kind]
    start = 1 if kind == "body" else 0  # body 0 is MuJoCo's implicit world body
    unnamed = [i for i in range(start, getattr(m, count)) if not mujoco.mj_id2name(m, obj, i)]
    assert unnamed == []


def test_one_second_of_kinematic_motion_raises_no_warning() -> None:
    s = CrossingScene()
    for k in range(11):  # 1 s at dt = 0.1 s
        t = 0.1 * k
        s.set_pedestrian(2.0, -4.0 + 1.4 * t, heading=0.2 * t, gaze=0.5 * np.sin(t))
        s.set_vehicle(20.0 - 10.0 * t)
        mujoco.mj_forward(s.model, s.data)
        assert not s.agents_in_contact()
    assert int(np.sum(s.data.warning.number)) == 0
    assert np.all(np.isfinite(s.data.xpos))


def test_geometry_parameters_reach_the_compiled_model() -> None:
    g = SiteGeometry(lane_width=5.0, crossing_width=6.0, kerb_near_y=-4.0, kerb_far_y=4.0)
    d = AgentDims(veh_length=5.0, ped_radius=0.3)
    s = CrossingScene(g, d)
    gid = lambda n: mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    assert s.model.geom_size[gid("road")][1] == pytest.approx(4.0)  # half of 8 m between kerbs
    assert s.model.geom_size[gid("zebra_stripe_0")][0] == pytest.approx(3.0)  # Z/2
    assert s.model.geom_pos[gid("lane_edge_far")][1] == pytest.approx(2.5)  # W/2
    assert s.model.geom_size[gid("vehicle_body")][0] == pytest.approx(2.5)
    assert s.model.geom_size[gid("pedestrian_body")][0] == pytest.approx(0.3)
    # 8 m of road with 0.5 m stripes and 0.5 m gaps: 8 stripes
    n_stripes = sum(
        1 for i in range(s.model.ngeom)
        if mujoco.mj_id2name(s.model, mujoco.mjtObj.mjOBJ_GEOM, i).startswith("zebra_stripe_"))
    assert n_stripes == 8


def test_pose_writers_and_named_readers_agree() -> None:
    s = CrossingScene()
    s.set_pedestrian(1.5, -3.0, heading=np.pi / 2, gaze=0.0)
    s.set_vehicle(12.0)
    s.forward()
    np.testing.assert_allclose(s.pedestrian_position(), [1.5, -3.0])
    np.testing.assert_allclose(s.vehicle_position(), [12.0, 0.0])
    # heading pi/2 (towards +x): the gaze site lies on the +x side of the body
    sid = mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_SITE, "pedestrian_gaze")
    assert s.data.site_xpos[sid][0] > 1.5 + 0.2


def test_contact_is_decided_by_mujoco_at_the_exact_boundary() -> None:
    # Vehicle half width 0.9 m + pedestrian radius 0.25 m = 1.15 m between centres.
    s = CrossingScene()
    assert s.collides(0.0, -1.14, 0.0, 0.0)
    assert not s.collides(0.0, -1.16, 0.0, 0.0)
    # Along x: half length 2.25 + 0.25 = 2.5 m
    assert s.collides(2.49, 0.0, 0.0, 0.0) and not s.collides(2.51, 0.0, 0.0, 0.0)
    # batched call gives per-environment answers
    out = s.collides(np.array([0.0, 0.0, 30.0]), np.array([0.0, -3.0, 0.0]), 0.0, 0.0)
    assert out.tolist() == [True, False, False]


def test_mocap_trap_is_avoided_agents_have_free_joints() -> None:
    m = CrossingScene().model
    for body in ("pedestrian", "vehicle"):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        assert m.body_mocapid[bid] == -1
        assert m.jnt_type[m.body_jntadr[bid]] == mujoco.mjtJoint.mjJNT_FREE
