"""``CrossingEnv`` render modes, as PettingZoo's ParallelEnv and Gymnasium document them:
``metadata["render_modes"]`` and ``metadata["render_fps"]``, ``render()`` returning an
(H, W, 3) uint8 array in "rgb_array" mode and None without a render mode."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pedmujoco.envs.env import PED, VEH, CrossingEnv
from pedmujoco.sim.batch import SimConfig
from pedmujoco.views.camera import segment_centroid
from pedmujoco.views.gl import GLUnavailable, make_renderer
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import StartState

W, H = 160, 120  # px


@pytest.fixture(scope="module")
def gl() -> None:
    try:
        make_renderer(CrossingScene().model, W, H).close()
    except GLUnavailable as e:
        pytest.skip(f"no OpenGL backend on this machine, nothing can be rendered: {e}")


def test_metadata_declares_rgb_array_and_fps_is_one_over_dt() -> None:
    assert "rgb_array" in CrossingEnv.metadata["render_modes"]
    assert CrossingEnv(config=SimConfig()).metadata["render_fps"] == pytest.approx(10.0)
    env = CrossingEnv(config=replace(SimConfig(), dt=0.05))
    assert env.metadata["render_fps"] == pytest.approx(20.0)  # the instance's own dt
    assert CrossingEnv.metadata["render_fps"] == pytest.approx(10.0)  # class default untouched


def test_no_render_mode_creates_no_renderer_and_render_returns_none() -> None:
    env = CrossingEnv("VMC")
    assert env.render_mode is None
    env.reset(seed=0)
    for _ in range(5):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.render() is None
    assert env._renderer is None  # nothing was built, so nothing is paid per step
    env.close()


def test_bad_render_mode_and_bad_view_are_refused_at_construction() -> None:
    with pytest.raises(ValueError, match="render_mode 'human'.*rgb_array"):
        CrossingEnv(render_mode="human")
    with pytest.raises(ValueError, match="unknown view 'side'.*top"):
        CrossingEnv(render_mode="rgb_array", render_view="side")


def _vehicle_column(env: CrossingEnv) -> float:
    """Image column (px) of the vehicle in the top view of the state the env last rendered,
    from a segmentation render of the renderer's own posed scene."""
    live = env._renderer
    r = live.renderer
    r.enable_segmentation_rendering()
    try:
        r.update_scene(live.scene.data, camera="top_view")
        c = segment_centroid(r.render(), live.scene.veh_geom)
    finally:
        r.disable_segmentation_rendering()
    assert c is not None and c[2] > 10, "vehicle not visible in the top view"
    return c[0]


def test_rgb_array_is_a_non_blank_frame_that_follows_the_vehicle(gl: None) -> None:
    env = CrossingEnv("NC", render_mode="rgb_array", render_width=W, render_height=H)
    env.reset(seed=0, options={"start_state": StartState(-3.0, -4.0, 1.2, 0.0, 15.0, 10.0)})
    img0 = env.render()
    u0 = _vehicle_column(env)
    assert isinstance(img0, np.ndarray)
    assert img0.shape == (H, W, 3) and img0.dtype == np.uint8
    assert len(np.unique(img0.reshape(-1, 3), axis=0)) > 20 and img0.std() > 10.0
    # The vehicle drives towards -x for 1 s (10 m): in the top view (+x to the right)
    # it moves left.
    for _ in range(10):
        env.step({PED: np.array([0.0, 0.0]), VEH: np.array([0.0])})
    img1 = env.render()
    assert img1 is not None and not np.array_equal(img1, img0)
    assert _vehicle_column(env) < u0 - 10
    # Several views by name, side by side.
    env.render_view = ["top", "pedestrian", "driver"]
    frame = env.render()
    assert frame is not None and frame.shape == (H, 3 * W, 3)
    assert np.array_equal(frame[:, :W], img1)
    env.close()
    assert env._renderer is None
