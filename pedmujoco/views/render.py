"""Offscreen MuJoCo rendering of an episode: top view, pedestrian gaze view, driver view.

Why: researchers need to see an episode the way the model sees it. The
pedestrian's eye camera (``pedestrian_eye``) sits in the head body, which turns
with the gaze hinge, so its optical axis is the gaze direction: what is near the
image centre is foveal, what is near the edge is peripheral (and, with acuity
on, almost unseen). Overlays show the perception model next to the truth:

- red capsule: the gaze ray (top and driver views; in the pedestrian's view it is
  the optical axis, the image centre);
- translucent orange box: the vehicle where the pedestrian believes it is (belief
  mean), and an orange bar beside the far lane edge spanning the belief mean
  +- 2 sd of the vehicle centre (clipped to the road);
- translucent magenta ellipse: the driver's belief of the pedestrian, 2 sd.

Backend: see :mod:`pedmujoco.views.gl` (EGL by default; :class:`~pedmujoco.views.gl.GLUnavailable`
when there is none). The command line that loads a run and renders it is
``python -m training.views render`` (docs/views.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence

import mujoco
import numpy as np
from PIL import Image, ImageDraw

from pedmujoco.humans.vision import eccentricity_deg
from pedmujoco.sim.config import SimConfig
from pedmujoco.views.gl import DEFAULT_HEIGHT, DEFAULT_WIDTH, make_renderer
from pedmujoco.views.image_io import write_pngs, write_video
from pedmujoco.views.trace import EpisodeTrace
from pedmujoco.world.context import ContextReplay
from pedmujoco.world.scene import CrossingScene

VIEWS: dict[str, str] = {"top": "top_view", "pedestrian": "pedestrian_eye", "driver": "driver_eye"}
"""View name (CLI) -> MuJoCo camera name in assets/xml/crossing.xml."""

GAZE_RAY_LENGTH = 25.0  # m, drawn length of the gaze ray
GAZE_RAY_RADIUS = 0.08  # m
BELIEF_BAR_HALF_WIDTH = 0.15  # m, across the road
BELIEF_SD_MULT = 2.0  # the interval drawn is mean +- 2 sd
HEADLIGHT_DIFFUSE = 0.25  # rendering only, see _soften_headlight
HEADLIGHT_AMBIENT = 0.35
_MIN_OVERLAY_SIZE = 0.05  # m, so a near-certain belief is still visible
_RGBA_GAZE = np.array([0.9, 0.1, 0.1, 1.0], np.float32)
_RGBA_VEH_BELIEF = np.array([1.0, 0.55, 0.0, 0.35], np.float32)
_RGBA_VEH_INTERVAL = np.array([1.0, 0.55, 0.0, 0.9], np.float32)
_RGBA_PED_BELIEF = np.array([0.85, 0.1, 0.85, 0.35], np.float32)
_IDENTITY = np.eye(3).reshape(-1)


# --------------------------------------------------------------------------------------
# pose and overlays
def place(scene: CrossingScene, trace: EpisodeTrace, k: int) -> None:
    """Pose both bodies (and the gaze hinge) at state ``k`` and update the cameras."""
    scene.set_pedestrian(float(trace.ped_x[k]), float(trace.ped_y[k]),
                         float(trace.ped_heading[k]), float(trace.gaze[k]))
    scene.set_vehicle(float(trace.veh_x[k]), float(trace.veh_y[k]))
    ctx = getattr(trace, "context", None)  # the replayed road users at state k (None: none)
    if ctx is not None:
        scene.show_context(ctx.kind, ctx.pos[k], ctx.heading[k], ctx.valid[k])
    mujoco.mj_kinematics(scene.model, scene.data)
    mujoco.mj_camlight(scene.model, scene.data)  # camera poses are not set by mj_kinematics


def _add_geom(mjv_scene: mujoco.MjvScene, gtype: int, size: Sequence[float],
              pos: Sequence[float] | np.ndarray, rgba: np.ndarray,
              mat: np.ndarray = _IDENTITY) -> mujoco.MjvGeom | None:
    if mjv_scene.ngeom >= mjv_scene.maxgeom:
        return None
    g = mjv_scene.geoms[mjv_scene.ngeom]
    mujoco.mjv_initGeom(g, gtype, np.asarray(size, float), np.asarray(pos, float),
                        np.asarray(mat, float), rgba)
    g.category = mujoco.mjtCatBit.mjCAT_DECOR
    mjv_scene.ngeom += 1
    return g


def add_overlays(mjv_scene: mujoco.MjvScene, scene: CrossingScene, trace: EpisodeTrace, k: int,
                 gaze_ray: bool = True) -> None:
    """Append the perception overlays of state ``k`` to an updated ``MjvScene``."""
    d, g = scene.dims, scene.geometry
    road_half = g.road_length / 2
    # Gaze ray from the eye along heading + gaze (direction (sin, cos), docs/design.md "Frame").
    if gaze_ray:
        eye = np.array([trace.ped_x[k], trace.ped_y[k], d.ped_eye_height])
        gh = float(trace.ped_heading[k] + trace.gaze[k])
        end = eye + GAZE_RAY_LENGTH * np.array([math.sin(gh), math.cos(gh), 0.0])
        geom = _add_geom(mjv_scene, mujoco.mjtGeom.mjGEOM_CAPSULE, [GAZE_RAY_RADIUS, 1, 0], eye, _RGBA_GAZE)
        if geom is not None:
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, GAZE_RAY_RADIUS, eye, end)
    # Vehicle as the pedestrian perceives it: a ghost at the belief mean, and mean +- 2 sd.
    mean = float(trace.veh_x_est[k])
    sd = math.sqrt(max(float(trace.veh_x_var[k]), 0.0))
    if abs(mean) < road_half:
        _add_geom(mjv_scene, mujoco.mjtGeom.mjGEOM_BOX,
                  [d.veh_length / 2, d.veh_width / 2, d.veh_height / 2],
                  [mean, float(trace.veh_y[k]), d.veh_height / 2], _RGBA_VEH_BELIEF)
    lo = max(mean - BELIEF_SD_MULT * sd, -road_half)
    hi = min(mean + BELIEF_SD_MULT * sd, road_half)
    if hi > lo - 2 * _MIN_OVERLAY_SIZE:
        half = max((hi - lo) / 2, _MIN_OVERLAY_SIZE)
        _add_geom(mjv_scene, mujoco.mjtGeom.mjGEOM_BOX, [half, BELIEF_BAR_HALF_WIDTH, 0.05],
                  [(lo + hi) / 2, g.lane_far_y + BELIEF_BAR_HALF_WIDTH, 0.2], _RGBA_VEH_INTERVAL)
    # Pedestrian as the driver perceives them: a flat 2-sd ellipse at the belief mean.
    px, py = float(trace.ped_est[k, 0]), float(trace.ped_est[k, 1])
    sx, sy = (BELIEF_SD_MULT * math.sqrt(max(float(v), 0.0)) for v in trace.ped_var[k, :2])
    if abs(px) < road_half and abs(py) < road_half:
        _add_geom(mjv_scene, mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                  [max(sx, d.ped_radius), max(sy, d.ped_radius), 0.03], [px, py, 0.1], _RGBA_PED_BELIEF)


# --------------------------------------------------------------------------------------
# the renderer
class EpisodeRenderer:
    """Renders states of one trace from the named views; owns one GL context."""

    def __init__(self, trace: EpisodeTrace, width: int = DEFAULT_WIDTH,
                 height: int = DEFAULT_HEIGHT) -> None:
        self.trace = trace
        self.scene = picture_scene(trace.config, trace.context)
        _soften_headlight(self.scene.model)
        self.width, self.height = width, height
        self.renderer = make_renderer(self.scene.model, width, height)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> EpisodeRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def view(self, k: int, view: str, overlays: bool = True) -> np.ndarray:
        """RGB image (height, width, 3) uint8 of state ``k`` from ``view``."""
        cam = camera_name(view)
        place(self.scene, self.trace, k)
        self.renderer.update_scene(self.scene.data, camera=cam)
        if overlays:
            add_overlays(self.renderer.scene, self.scene, self.trace, k, gaze_ray=view != "pedestrian")
        return self.renderer.render().copy()

    def frame(self, k: int, views: Sequence[str], labels: bool = True) -> np.ndarray:
        """The requested views of state ``k`` side by side, each labelled."""
        imgs = [self.view(k, v) for v in views]
        if labels:
            imgs = [_label(im, _caption(self.trace, k, v)) for im, v in zip(imgs, views, strict=True)]
        return np.concatenate(imgs, axis=1)

    def frames(self, views: Sequence[str]) -> Iterator[np.ndarray]:
        for k in range(self.trace.n_steps + 1):
            yield self.frame(k, views)


def picture_scene(c: SimConfig, ctx: ContextReplay | None = None) -> CrossingScene:
    """A renderer's own scene of ``c``'s site, with a body for each track of ``ctx``.

    The context bodies wait far out of view (``CrossingScene.park_context``), which makes
    MuJoCo's model extent, and with it the cameras' near and far planes (``vis.map.znear``
    times the extent), some 15x larger: near objects would be clipped away. The extent and
    centre are therefore those of the same site without context bodies (a trace without
    context gets that scene itself, the views of before, byte for byte). ``slots`` per kind:
    the most numerous kind's tracks."""
    plain = CrossingScene(c.geometry, c.dims, stripes=c.right_of_way == "zebra")  # none: a plain road
    if ctx is None or not ctx.n_tracks:
        return plain
    slots = max(ctx.n_peds, ctx.n_tracks - ctx.n_peds)
    scene = CrossingScene(c.geometry, c.dims, stripes=c.right_of_way == "zebra", context_slots=slots)
    scene.model.stat.extent = plain.model.stat.extent
    scene.model.stat.center[:] = plain.model.stat.center
    return scene


def _soften_headlight(model: mujoco.MjModel) -> None:
    """Dim this copy's headlight: with the scene's sun it washes the pavement out to white
    in the top view. Only the renderer's own model is changed, never the env's."""
    model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
    model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT


def camera_name(view: str) -> str:
    try:
        return VIEWS[view]
    except KeyError:
        raise ValueError(f"unknown view {view!r}; views: {', '.join(VIEWS)}") from None


def parse_views(text: str) -> list[str]:
    views = [v.strip() for v in text.split(",") if v.strip()]
    if not views:
        raise ValueError("--views is empty; choose from " + ", ".join(VIEWS))
    for v in views:
        camera_name(v)
    return views


def _caption(trace: EpisodeTrace, k: int, view: str) -> str:
    t = float(trace.t[k])
    if view == "pedestrian":
        ecc = float(eccentricity_deg(trace.ped_x[k], trace.ped_y[k], trace.gaze_heading()[k],
                                     trace.veh_x[k], trace.veh_y[k]))
        return f"pedestrian  gaze {math.degrees(trace.gaze[k]):+.0f} deg  ecc {ecc:.0f} deg"
    if view == "driver":
        return f"driver  {trace.veh_speed[k]:.1f} m/s"
    return f"top  {trace.variant}  t = {t:.1f} s"


def _label(img: np.ndarray, text: str) -> np.ndarray:
    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, im.width, 14], fill=(0, 0, 0))
    draw.text((3, 2), text, fill=(255, 255, 255))
    return np.asarray(im)


def render_episode(trace: EpisodeTrace, views: Sequence[str] = tuple(VIEWS),
                   out: str | os.PathLike[str] | None = None,
                   frames_dir: str | os.PathLike[str] | None = None,
                   width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> int:
    """Render every state of ``trace`` to an mp4 (``out``) or PNGs (``frames_dir``)."""
    if (out is None) == (frames_dir is None):
        raise ValueError("render_episode: give exactly one of out= (mp4) or frames_dir= (PNGs)")
    with EpisodeRenderer(trace, width, height) as r:
        if out is not None:
            return write_video(r.frames(views), out, fps=1.0 / trace.dt)
        return write_pngs(r.frames(views), frames_dir)  # type: ignore[arg-type]
