"""``CrossingEnv.render()``: the current state of a live env as an RGB image.

Why a module of its own: the env must not pay for rendering unless a user asks
for it (``render_mode=None`` creates nothing), and the episode renderer
(:mod:`pedmujoco.views.render`) draws from a recorded trace, not from a running
simulator. This class owns its own copy of the scene (the env's copy decides
collisions and is never touched) and one offscreen GL context, created on the
first ``render()`` call. Poses and perception overlays are the episode
renderer's (:func:`pedmujoco.views.render.place`, :func:`pedmujoco.views.render.add_overlays`),
read from the simulator's arrays at batch index 0, so a live frame and a frame of
the recorded trace of the same state are the same picture.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pedmujoco.sim.batch import BatchSim
from pedmujoco.views import render as R
from pedmujoco.world.scene import CrossingScene


def parse_render_views(views: str | Sequence[str]) -> tuple[str, ...]:
    """``"top"``, ``"top,pedestrian"`` or ``["top", "driver"]`` -> checked view names."""
    names = R.parse_views(views) if isinstance(views, str) else [str(v) for v in views]
    if not names:
        raise ValueError("render_view is empty; choose from " + ", ".join(R.VIEWS))
    for v in names:
        R.camera_name(v)  # raises ValueError naming the known views
    return tuple(names)


class LiveRenderer:
    """Renders episode 0 of a :class:`BatchSim` from named views; created lazily by the env."""

    def __init__(self, sim: BatchSim, width: int = R.DEFAULT_WIDTH, height: int = R.DEFAULT_HEIGHT
                 ) -> None:
        self.sim = sim
        self.scene = CrossingScene(sim.cfg.geometry, sim.cfg.dims,
                                   stripes=sim.cfg.right_of_way == "zebra")  # none: a plain road
        R._soften_headlight(self.scene.model)  # the renderer's own model only
        self.renderer = R.make_renderer(self.scene.model, width, height)

    def view(self, view: str, overlays: bool = True) -> np.ndarray:
        """(height, width, 3) uint8 image of the current state from one view."""
        cam = R.camera_name(view)
        state = _SimState(self.sim)
        R.place(self.scene, state, 0)  # type: ignore[arg-type]  # duck-typed like a trace
        self.renderer.update_scene(self.scene.data, camera=cam)
        if overlays:
            R.add_overlays(self.renderer.scene, self.scene, state, 0,  # type: ignore[arg-type]
                           gaze_ray=view != "pedestrian")
        return self.renderer.render().copy()

    def frame(self, views: Sequence[str]) -> np.ndarray:
        """The views side by side: (height, width * len(views), 3) uint8."""
        return np.concatenate([self.view(v) for v in views], axis=1)

    def close(self) -> None:
        self.renderer.close()


class _SimState:
    """The attributes :func:`pedmujoco.views.render.place` and ``add_overlays`` read from a trace,
    taken from the simulator's (N,) arrays (index 0 is the env's one episode)."""

    def __init__(self, sim: BatchSim) -> None:
        ped, veh = sim.ped, sim.veh
        self.ped_x, self.ped_y, self.ped_heading, self.gaze = ped.x, ped.y, ped.heading, ped.gaze
        self.veh_x, self.veh_y = veh.x, veh.y
        self.veh_x_est, self.veh_x_var = sim.percept.veh_x_est, sim.percept.veh_x_var
        self.ped_est, self.ped_var = sim.percept.ped_est, sim.percept.ped_var
