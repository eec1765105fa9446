"""Where an object appears in a camera image: pixel column -> angle, segmentation centroid.

Why: the pedestrian's eye camera must look along the gaze, so the eccentricity the
perception model uses (``vision.eccentricity_deg``) can be checked against where the
vehicle actually appears in the rendered pedestrian view (tests/test_render.py).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from pedmujoco.world.scene import CrossingScene


def horizontal_angle_deg(u_px: float, width: int, height: int, fovy_deg: float) -> float:
    """Horizontal angle (deg) of image column ``u_px`` from the optical axis; + = right.

    Pinhole camera with square pixels: the focal length in pixels is
    ``(height / 2) / tan(fovy / 2)`` (MuJoCo's fovy is vertical), and a point at
    lateral X, depth Z projects to ``u = width/2 + f X / Z``; the horizontal angle
    ``atan(X / Z)`` does not depend on the point's height.
    """
    f = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
    return math.degrees(math.atan((u_px - width / 2) / f))


def segment_centroid(seg: np.ndarray, objid: int, objtype: int = int(mujoco.mjtObj.mjOBJ_GEOM)
                     ) -> tuple[float, float, int] | None:
    """(u, v) pixel-centre centroid and pixel count of one object in a segmentation image."""
    mask = (seg[..., 0] == objid) & (seg[..., 1] == objtype)
    n = int(mask.sum())
    if n == 0:
        return None
    vs, us = np.nonzero(mask)
    return float(us.mean() + 0.5), float(vs.mean() + 0.5), n


def rendered_vehicle_eccentricity(renderer: mujoco.Renderer, scene: CrossingScene,
                                  camera: str = "pedestrian_eye") -> tuple[float, int] | None:
    """(|angle| in deg between the camera's axis and the vehicle's pixel centroid, pixel count),
    from a segmentation render of the posed scene; None if no vehicle pixel is visible."""
    renderer.enable_segmentation_rendering()
    try:
        renderer.update_scene(scene.data, camera=camera)
        seg = renderer.render()
    finally:
        renderer.disable_segmentation_rendering()
    c = segment_centroid(seg, scene.veh_geom)
    if c is None:
        return None
    cam_id = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    fovy = float(scene.model.cam_fovy[cam_id])
    ang = horizontal_angle_deg(c[0], renderer.width, renderer.height, fovy)
    return abs(ang), c[2]
