"""``CrossingEnv.render()``: the current state of a live env as an RGB image.

Why a module of its own: the env must not pay for rendering unless a user asks
for it (``render_mode=None`` creates nothing), and the episode renderer
(:mod:`pedmujoco.views.render`) draws from a recorded trace, not from a running
simulator. This class owns its own copy of the scene (the env's copy decides
collisions and is never touched) and one offscreen GL context, created on the
first ``render()`` call. Poses and perception overlays are the episode
renderer's (:func:`pedmujoco.views.render.place`, :func:`pedmujoco.views.render.add_overlays`),
read from the simulator's arrays at batch index 0, so a live frame and a frame of
the recorded trace of the same state are the same picture, the context road users of an
episode that replays some included (the env hands its replay over, ``set_context``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pedmujoco.sim.batch import BatchSim
from pedmujoco.views import render as R
from pedmujoco.world.context import ContextReplay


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
        self.sim, self.size = sim, (width, height)
        self.context: ContextReplay | None = None  # the episode's replayed road users (set_context)
        self._build(None)

    def _build(self, ctx: ContextReplay | None) -> None:
        self.scene = R.picture_scene(self.sim.cfg, ctx)  # its own copy, with the context's bodies
        R._soften_headlight(self.scene.model)  # the renderer's own model only
        self.renderer = R.make_renderer(self.scene.model, *self.size)

    def set_context(self, ctx: ContextReplay | None) -> None:
        """The context the env's episode replays (None: none); a crowd larger than the scene's
        slots gets a new scene (and GL context)."""
        self.context = ctx
        have = self.scene.context_slots
        if ctx is not None and max(ctx.n_peds, ctx.n_tracks - ctx.n_peds) > have:
            self.renderer.close()
            self._build(ctx)

    def view(self, view: str, overlays: bool = True) -> np.ndarray:
        """(height, width, 3) uint8 image of the current state from one view."""
        cam = R.camera_name(view)
        state = _SimState(self.sim, self.context)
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

    def __init__(self, sim: BatchSim, context: ContextReplay | None = None) -> None:
        ped, veh = sim.ped, sim.veh
        self.context = None if context is None else context.at_steps(sim.steps[:1])  # now
        self.ped_x, self.ped_y, self.ped_heading, self.gaze = ped.x, ped.y, ped.heading, ped.gaze
        self.veh_x, self.veh_y = veh.x, veh.y
        self.veh_x_est, self.veh_x_var = sim.percept.veh_x_est, sim.percept.veh_x_var
        self.ped_est, self.ped_var = sim.percept.ped_est, sim.percept.ped_var
