"""Rendering: every view shows the scene, the gaze camera looks along the gaze, and the
vehicle's eccentricity measured in pixels agrees with the one the environment uses."""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import pytest

import pedmujoco.views.camera as C
import pedmujoco.views.gl as G
import pedmujoco.views.render as R
from pedmujoco.envs.episode import run_episode
from pedmujoco.envs.policy import ConstantPolicy, RandomPolicy
from pedmujoco.humans.vision import eccentricity_deg
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import StartState

W, H = 320, 240  # px


@pytest.fixture(scope="module")
def scene_and_renderer():
    scene = CrossingScene()
    try:
        r = G.make_renderer(scene.model, W, H)
    except G.GLUnavailable as e:
        pytest.skip(f"no OpenGL backend on this machine, nothing can be rendered: {e}")
    yield scene, r
    r.close()


def _pose(scene: CrossingScene, px: float, py: float, heading: float, gaze: float, vx: float) -> None:
    scene.set_pedestrian(px, py, heading, gaze)
    scene.set_vehicle(vx, 0.0)
    mujoco.mj_kinematics(scene.model, scene.data)
    mujoco.mj_camlight(scene.model, scene.data)


def _segmentation(r: mujoco.Renderer, scene: CrossingScene, camera: str) -> np.ndarray:
    r.enable_segmentation_rendering()
    try:
        r.update_scene(scene.data, camera=camera)
        return r.render().copy()
    finally:
        r.disable_segmentation_rendering()


def _pixels_of(seg: np.ndarray, geom_id: int) -> int:
    return int(((seg[..., 0] == geom_id) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))).sum())


def _bearing(px: float, py: float, tx: float, ty: float) -> float:
    """Heading (rad, from +y towards +x) of the line from (px, py) to (tx, ty)."""
    return math.atan2(tx - px, ty - py)


# --- every view renders the scene ------------------------------------------------------
def test_each_view_renders_a_non_blank_frame_with_the_expected_objects(scene_and_renderer):
    scene, _ = scene_and_renderer
    # Pedestrian at the kerb looking at the vehicle 15 m upstream: every camera sees something.
    trace = run_episode(ConstantPolicy("NC"), seed=0,
                        start_state=StartState(0.0, -2.5, 1.2, 0.0, 15.0, 8.0))
    with R.EpisodeRenderer(trace, W, H) as er:
        for view in R.VIEWS:
            img = er.view(0, view)
            assert img.shape == (H, W, 3)
            # Not blank: many distinct colours and real contrast, not one fill colour.
            assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20, view
            assert img.std() > 10.0, view
        # What each camera should see: the top view and the pedestrian (turned towards it)
        # see the vehicle; the driver sees the pedestrian standing at the crossing ahead.
        er.scene.set_pedestrian(0.0, -2.5, 0.0, _bearing(0.0, -2.5, 15.0, 0.0))
        mujoco.mj_kinematics(er.scene.model, er.scene.data)
        mujoco.mj_camlight(er.scene.model, er.scene.data)
        assert _pixels_of(_segmentation(er.renderer, er.scene, "top_view"), er.scene.veh_geom) > 50
        assert _pixels_of(_segmentation(er.renderer, er.scene, "pedestrian_eye"), er.scene.veh_geom) > 50
        assert _pixels_of(_segmentation(er.renderer, er.scene, "driver_eye"), er.scene.ped_geom) > 20


def test_overlays_add_the_perceived_vehicle_and_the_gaze_ray(scene_and_renderer):
    """A noisy-belief variant draws extra geoms: the frame with overlays differs from the
    frame without them, and only where overlays are drawn (the rest is the same scene)."""
    trace = run_episode(RandomPolicy("VC", seed=1), seed=1)
    with R.EpisodeRenderer(trace, W, H) as er:
        k = trace.n_steps // 2
        with_o = er.view(k, "top", overlays=True).astype(int)
        without = er.view(k, "top", overlays=False).astype(int)
    changed = np.any(with_o != without, axis=-1).mean()
    assert 0.001 < changed < 0.5


# --- the gaze camera looks along the gaze ----------------------------------------------
def test_vehicle_visible_when_gaze_points_at_it_and_not_when_away(scene_and_renderer):
    scene, r = scene_and_renderer
    px, py, heading, vx = -2.0, -3.0, 0.0, 18.0
    towards = _bearing(px, py, vx, 0.0) - heading  # gaze relative to the body, rad
    for gaze, visible in ((towards, True), (towards - math.radians(150), False),
                          (towards - math.radians(90), False)):
        _pose(scene, px, py, heading, gaze, vx)
        n = _pixels_of(_segmentation(r, scene, "pedestrian_eye"), scene.veh_geom)
        ecc = float(eccentricity_deg(px, py, heading + gaze, vx, 0.0))
        if visible:
            assert n > 50, f"gaze at the vehicle (ecc {ecc:.0f} deg) but only {n} vehicle pixels"
        else:
            assert n == 0, f"gaze away from the vehicle (ecc {ecc:.0f} deg) but {n} vehicle pixels"


def test_segmentation_eccentricity_matches_the_environment_within_1_deg(scene_and_renderer):
    """The pixel centroid of the vehicle, turned into an angle with the camera's fovy,
    agrees with ``vision.eccentricity_deg`` (the env's) within 1 deg.

    Poses: the vehicle 20-32 m from the pedestrian and within 25 deg of the gaze. Closer
    than that two known geometric effects exceed 1 deg (docs/views.md): the centroid of a
    box's visible pixels is not the projection of its centre (perspective), and the eye
    camera sits 0.3 m ahead of the body centre, which the env takes as the eye.
    """
    scene, _ = scene_and_renderer
    big = G.make_renderer(scene.model, 640, 480)  # finer pixels: centroid quantisation << 0.1 deg
    rng = np.random.default_rng(8)
    errors = []
    try:
        while len(errors) < 16:
            px, py = rng.uniform(-8.0, 8.0), rng.uniform(-7.0, -2.0)
            vx = rng.uniform(px + 15.0, px + 32.0)
            if not 20.0 <= math.hypot(vx - px, py) <= 32.0:
                continue
            heading = rng.uniform(-0.5, 0.5)
            offset = math.radians(rng.uniform(-25.0, 25.0))
            gaze = _bearing(px, py, vx, 0.0) - offset - heading
            _pose(scene, px, py, heading, gaze, vx)
            got = C.rendered_vehicle_eccentricity(big, scene)
            assert got is not None
            want = float(eccentricity_deg(px, py, heading + gaze, vx, 0.0))
            errors.append(got[0] - want)
    finally:
        big.close()
    print("max |rendered - analytic| eccentricity, deg:", max(abs(e) for e in errors))
    assert max(abs(e) for e in errors) < 1.0, errors


def test_horizontal_angle_is_half_the_horizontal_field_of_view_at_the_image_edge():
    # fovy 90 deg at 4:3: tan(half hfov) = 4/3 -> 53.13 deg at the right edge, 0 at the centre.
    assert C.horizontal_angle_deg(W / 2, W, H, 90.0) == 0.0
    assert math.isclose(C.horizontal_angle_deg(W, W, H, 90.0), math.degrees(math.atan(4 / 3)))
    assert math.isclose(C.horizontal_angle_deg(0, W, H, 90.0), -math.degrees(math.atan(4 / 3)))


# --- outputs ---------------------------------------------------------------------------
def test_png_frames_one_per_state(scene_and_renderer, tmp_path):
    trace = run_episode(ConstantPolicy("NC", ped_speed=2.0, veh_accel=2.0), seed=3)
    n = R.render_episode(trace, ["top"], frames_dir=tmp_path / "frames", width=160, height=120)
    files = sorted((tmp_path / "frames").glob("*.png"))
    assert n == len(files) == trace.n_steps + 1


# --- no GL never crashes training or evaluation ------------------------------------------
def test_render_failure_warns_once_and_returns_none(monkeypatch):
    def no_gl(*a, **k):
        raise G.GLUnavailable("no OpenGL backend (test)")

    monkeypatch.setattr(G, "_warned", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert G.render_safely(no_gl) is None
        assert G.render_safely(no_gl) is None
    assert len([w for w in caught if "rendering disabled" in str(w.message)]) == 1


def test_missing_backend_gives_a_clear_error(monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("eglInitialize failed")

    monkeypatch.setattr(G.mujoco, "Renderer", broken)
    with pytest.raises(G.GLUnavailable, match="no OpenGL backend.*MUJOCO_GL"):
        G.make_renderer(CrossingScene().model)
    trace = run_episode(ConstantPolicy("NC"), seed=0)
    with pytest.warns(RuntimeWarning, match="rendering disabled"):
        monkeypatch.setattr(G, "_warned", set())
        assert G.render_safely(R.render_episode, trace, ["top"], frames_dir="unused") is None
