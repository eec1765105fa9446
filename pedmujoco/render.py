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

Backend: ``MUJOCO_GL=egl`` is the default (Mesa's EGL renders on the CPU on these
machines, DESIGN.md section 3). Without a working GL backend every entry point
raises :class:`GLUnavailable` with a message that says what to set; training and
evaluation call :func:`render_safely`, which turns that into one warning.

CLI::

    python -m pedmujoco.render --run RUN_DIR [--data PATH --pair ID | --seed S] \
        [--views top,pedestrian,driver] --out EPISODE.mp4   (or --frames DIR)
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, where we are first

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable, Iterable, Iterator, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, TypeVar  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pedmujoco.atomic import atomic_path
from pedmujoco.scene import CrossingScene  # noqa: E402
from pedmujoco.trace import EpisodeTrace  # noqa: E402

VIEWS: dict[str, str] = {"top": "top_view", "pedestrian": "pedestrian_eye", "driver": "driver_eye"}
"""View name (CLI) -> MuJoCo camera name in assets/xml/crossing.xml."""

DEFAULT_WIDTH = 320  # px
DEFAULT_HEIGHT = 240  # px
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


class GLUnavailable(RuntimeError):
    """No OpenGL backend could create an offscreen context."""


# --------------------------------------------------------------------------------------
# backend
def _ensure_egl_default() -> None:
    """If mujoco was imported before this module and nobody chose a backend, use EGL.

    ``mujoco`` reads ``MUJOCO_GL`` once, at import; with it unset it picks GLFW,
    which needs a display these machines do not have. When the user did set
    ``MUJOCO_GL`` we respect it.
    """
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # pragma: no cover - other mujoco layouts
        return
    chosen = getattr(gl_context, "_MUJOCO_GL", None)
    if chosen == "" and platform.system() == "Linux" and os.environ.get("MUJOCO_GL", "") == "egl":
        try:
            from mujoco.egl import GLContext as EGLContext
        except Exception:  # noqa: BLE001 - reported when a renderer is created
            return
        gl_context.GLContext = EGLContext  # type: ignore[attr-defined]
        gl_context._MUJOCO_GL = "egl"  # type: ignore[attr-defined]


_ensure_egl_default()


def gl_backend() -> str:
    """The backend mujoco will use ('egl', 'osmesa', 'glfw', ...)."""
    try:
        from mujoco.rendering.classic import gl_context

        return str(getattr(gl_context, "_MUJOCO_GL", "") or "glfw")
    except ImportError:  # pragma: no cover
        return os.environ.get("MUJOCO_GL", "") or "glfw"


def make_renderer(model: mujoco.MjModel, width: int = DEFAULT_WIDTH,
                  height: int = DEFAULT_HEIGHT) -> mujoco.Renderer:
    """A ``mujoco.Renderer``, or :class:`GLUnavailable` saying which backend failed and why."""
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise ValueError(
            f"render size {width}x{height} exceeds the scene's offscreen buffer "
            f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} (crossing.xml <visual><global>)")
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # noqa: BLE001 - any backend failure means "no GL here"
        raise GLUnavailable(
            f"no OpenGL backend for offscreen rendering (MUJOCO_GL={gl_backend()!r}): {e}. "
            "On a headless Linux machine install Mesa's EGL (libegl1, libgl1-mesa-dri) and set "
            "MUJOCO_GL=egl (the default here), or MUJOCO_GL=osmesa with libosmesa6.") from e


_warned: set[str] = set()
T = TypeVar("T")


def render_safely(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
    """Call a rendering function; on any failure warn once per process and return None.

    Training and evaluation wrap every optional rendering call in this, so a machine
    without GL (or a broken driver) never loses a run for a picture.
    """
    try:
        return fn(*args, **kwargs)
    except Exception as e:  # noqa: BLE001 - rendering is optional by contract
        key = type(e).__name__
        if key not in _warned:
            _warned.add(key)
            warnings.warn(f"rendering disabled: {e}", RuntimeWarning, stacklevel=2)
        return None


# --------------------------------------------------------------------------------------
# pose and overlays
def place(scene: CrossingScene, trace: EpisodeTrace, k: int) -> None:
    """Pose both bodies (and the gaze hinge) at state ``k`` and update the cameras."""
    scene.set_pedestrian(float(trace.ped_x[k]), float(trace.ped_y[k]),
                         float(trace.ped_heading[k]), float(trace.gaze[k]))
    scene.set_vehicle(float(trace.veh_x[k]), float(trace.veh_y[k]))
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
    # Gaze ray from the eye along heading + gaze (direction (sin, cos), DESIGN.md s.1).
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
        self.scene = CrossingScene(trace.config.geometry, trace.config.dims)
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
        from pedmujoco.vision import eccentricity_deg

        ecc = float(eccentricity_deg(trace.ped_x[k], trace.ped_y[k], trace.gaze_heading()[k],
                                     trace.veh_x[k], trace.veh_y[k]))
        return f"pedestrian  gaze {math.degrees(trace.gaze[k]):+.0f} deg  ecc {ecc:.0f} deg"
    if view == "driver":
        return f"driver  {trace.veh_speed[k]:.1f} m/s"
    return f"top  {trace.variant}  t = {t:.1f} s"


def _label(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, im.width, 14], fill=(0, 0, 0))
    draw.text((3, 2), text, fill=(255, 255, 255))
    return np.asarray(im)


# --------------------------------------------------------------------------------------
# gaze geometry from pixels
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


# --------------------------------------------------------------------------------------
# outputs (temporary file, then rename)
def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike[str], fps: float) -> int:
    """Write frames to an mp4 (H.264 via imageio-ffmpeg); returns the frame count."""
    import imageio.v2 as imageio

    n = 0
    with atomic_path(path) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8,
                                ffmpeg_log_level="error") as w:
            for f in frames:
                w.append_data(f)  # type: ignore[attr-defined]  # the ffmpeg Writer
                n += 1
    return n


def write_pngs(frames: Iterable[np.ndarray], directory: str | os.PathLike[str]) -> int:
    """Write frames as ``frame_00000.png``...; the directory appears complete or not at all."""
    import imageio.v3 as iio

    out = Path(directory)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".tmp_{out.name}_"))
    n = 0
    try:
        for f in frames:
            iio.imwrite(tmp / f"frame_{n:05d}.png", f)
            n += 1
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return n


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


# --------------------------------------------------------------------------------------
# CLI
def add_episode_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments that choose the policy and the episode (shared with pedmujoco.record)."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", type=Path, help="training run folder (loaded by training.policy.load_run)")
    src.add_argument("--demo-policy", choices=("constant", "random"),
                     help="no trained run: a ConstantPolicy (walk straight, keep speed) or RandomPolicy")
    p.add_argument("--variant", default=None, help="variant for --demo-policy (default VMC)")
    p.add_argument("--data", type=Path, help="canonical data set (CSV); with --pair, the start state")
    p.add_argument("--pair", help="pair_id in --data whose first sample is the start state")
    p.add_argument("--seed", type=int, default=None,
                   help="episode seed (population, parameters, noise; start state if no --data). "
                        "Default 0")


def load_policy(args: argparse.Namespace):  # -> JointPolicy
    if args.run is not None:
        if not args.run.is_dir():
            raise SystemExit(f"--run {args.run}: not a directory")
        try:
            from training.policy import load_run
        except ImportError as e:
            raise SystemExit(f"--run needs training.policy.load_run, which is not importable: {e}") from e
        return load_run(args.run)
    from pedmujoco.policy import ConstantPolicy, RandomPolicy

    variant = args.variant or "VMC"
    if args.demo_policy == "constant":
        return ConstantPolicy(variant)
    return RandomPolicy(variant, seed=args.seed if args.seed is not None else 0)


def start_state_from_args(args: argparse.Namespace):  # -> (StartState | None, SiteGeometry | None)
    """The start state of ``--data PATH --pair ID`` (its first sample) and the data set's site."""
    if (args.data is None) != (args.pair is None):
        raise SystemExit("--data and --pair go together")
    if args.data is None:
        return None, None
    from data.canonical import load_set

    try:
        s = load_set(args.data)
        pair = s.by_id(args.pair)
    except (KeyError, ValueError, OSError) as e:
        raise SystemExit(f"--data {args.data} --pair {args.pair}: {e}") from e
    return pair.start_state(), s.site


def episodes_from_args(args: argparse.Namespace, n: int = 1) -> list[EpisodeTrace]:
    """``n`` episodes (seeds seed, seed + 1, ...) of the chosen policy.

    The simulation settings are the run's own (``policy.sim_config``: its dt, site,
    rewards), so the episode is the one the policy was trained in; a demo policy on
    ``--data`` gets the data set's site.
    """
    from dataclasses import replace

    from pedmujoco.sim import SimConfig
    from pedmujoco.trace import run_episode

    policy = load_policy(args)
    if args.run is None and args.variant is not None and policy.variant.name != args.variant:
        raise SystemExit(f"--variant {args.variant} does not match the policy")
    start, site = start_state_from_args(args)
    config = getattr(policy, "sim_config", None)
    if config is None:
        config = SimConfig(dt=policy.dt) if site is None else replace(SimConfig(dt=policy.dt), geometry=site)
    seed = args.seed if args.seed is not None else 0
    return [run_episode(policy, seed=seed + i, start_state=start, config=config) for i in range(n)]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pedmujoco.render", description=__doc__.split("\n")[0])
    add_episode_arguments(p)
    p.add_argument("--views", default="top,pedestrian,driver", help="comma list of " + ", ".join(VIEWS))
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", type=Path, help="mp4 file to write")
    out.add_argument("--frames", type=Path, help="directory of PNG frames to write instead")
    p.add_argument("--still", type=int, default=None,
                   help="write only state K as one PNG to --out (e.g. the docs image)")
    p.add_argument("--width", type=int, default=DEFAULT_WIDTH, help="px per view")
    p.add_argument("--height", type=int, default=DEFAULT_HEIGHT, help="px per view")
    args = p.parse_args(argv)
    try:
        views = parse_views(args.views)
    except ValueError as e:
        p.error(str(e))
    trace = episodes_from_args(args)[0]
    try:
        if args.still is not None:
            if args.out is None:
                p.error("--still writes one PNG to --out")
            k = min(max(args.still, 0), trace.n_steps)
            with EpisodeRenderer(trace, args.width, args.height) as r:
                write_png(r.frame(k, views), args.out)
            n = 1
        else:
            n = render_episode(trace, views, out=args.out, frames_dir=args.frames,
                               width=args.width, height=args.height)
    except GLUnavailable as e:
        print(f"pedmujoco.render: {e}", file=sys.stderr)
        return 2
    target = args.out if args.out is not None else args.frames
    print(f"wrote {n} frame(s) of a {trace.n_steps}-step {trace.variant} episode "
          f"({', '.join(f'{k}={v}' for k, v in trace.outcome.items() if v)}) to {target}")
    return 0


def write_png(img: np.ndarray, path: str | os.PathLike[str]) -> None:
    import imageio.v3 as iio

    with atomic_path(path) as tmp:
        iio.imwrite(tmp, img)


if __name__ == "__main__":
    raise SystemExit(main())
