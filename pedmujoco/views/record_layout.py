"""The rerun blueprint a recording opens with: the scene from above, the gaze, the time series.

Why a blueprint: without one the viewer guesses a layout from the entity tree (one
plot per ``plots/*`` leaf, dozens of them, and a 3-D view from an arbitrary eye), so
``rerun OUT.rrd`` first shows clutter. With it, every rollout is a tab laid out as

- left: **top-down** view of the site and both agents (a 3-D view with its eye
  straight above the crossing point, so the recording keeps one copy of the data:
  the same entities, seen from above, are the 2-D map), with the beliefs and the gaze
  ray; below it the **gaze**: the rendered pedestrian eye view when frames were
  recorded, else a first-person 3-D view that follows the pedestrian;
- right: time series of the **speeds** (pedestrian, vehicle), the **beliefs** with
  their sd (the pedestrian's of the vehicle's x and speed, the driver's of the
  pedestrian's x and y), the **gaze** and eccentricity, and the **reward terms** of
  both agents.

Entity paths are those of :mod:`pedmujoco.views.record`; the blueprint goes into the same
``.rrd`` file (``RecordingStream.save(path, default_blueprint=...)``).
"""

from __future__ import annotations

from collections.abc import Collection

import rerun.blueprint as rrb

TOP_EYE_HEIGHT_M = 70.0  # eye of the top-down view above the crossing point: the road's +-30 m in view


def _top_down(p: str, context: bool) -> rrb.Spatial3DView:
    return rrb.Spatial3DView(
        name="top-down", origin="/",
        contents=["+ /world/**", f"+ /{p}/pedestrian/**", f"+ /{p}/vehicle/**",
                  f"- /{p}/pedestrian/eye/**"] + ([f"+ /{p}/context/**"] if context else []),
        eye_controls=rrb.EyeControls3D(position=[0.0, -1.0, TOP_EYE_HEIGHT_M], look_target=[0.0, 0.0, 0.0],
                                       eye_up=[0.0, 1.0, 0.0]))


def _gaze(p: str, frames: bool, context: bool) -> rrb.View:
    if frames:
        return rrb.Spatial2DView(name="pedestrian gaze (eye camera)", origin=f"/{p}/pedestrian/eye")
    return rrb.Spatial3DView(
        name="pedestrian gaze (following the pedestrian)", origin="/",
        contents=["+ /world/**", f"+ /{p}/pedestrian/**", f"+ /{p}/vehicle/true",
                  f"- /{p}/pedestrian/eye/**"] + ([f"+ /{p}/context/**"] if context else []),
        eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.FirstPerson,
                                       tracking_entity=f"/{p}/pedestrian/true"))


def _series(p: str) -> rrb.Vertical:
    q = f"/{p}/plots"
    return rrb.Vertical(
        rrb.TimeSeriesView(name="speeds (m/s)", origin=f"{q}/state",
                           contents=[f"+ {q}/state/ped_speed_mps", f"+ {q}/state/veh_speed_mps"]),
        rrb.TimeSeriesView(name="pedestrian's belief of the vehicle x (m): true, mean, sd",
                           origin=f"{q}/belief", contents=[f"+ {q}/belief/veh_x_*"]),
        rrb.TimeSeriesView(name="pedestrian's belief of the vehicle speed (m/s): true, mean, sd",
                           origin=f"{q}/belief", contents=[f"+ {q}/belief/veh_speed_*"]),
        rrb.TimeSeriesView(name="driver's belief of the pedestrian x, y (m): true, mean, sd",
                           origin=f"{q}/belief", contents=[f"+ {q}/belief/ped_*"]),
        rrb.TimeSeriesView(name="gaze and eccentricity (deg)", origin=f"{q}/gaze"),
        rrb.TimeSeriesView(name="reward terms (per step)", origin=f"{q}/reward"),
    )


def rollout_layout(p: str, frames: bool, context: bool = False) -> rrb.Horizontal:
    """One rollout's tab: scene and gaze on the left, the time series on the right; ``context``:
    the 3-D views also show the rollout's context road users."""
    return rrb.Horizontal(rrb.Vertical(_top_down(p, context), _gaze(p, frames, context), row_shares=[2, 1]),
                          _series(p),
                          column_shares=[3, 2], name=p)


def recording_blueprint(rollouts: list[str], frames: bool, context: Collection[str] = ()) -> rrb.Blueprint:
    """The blueprint of a recording of ``rollouts`` (entity prefixes): a tab per rollout;
    those in ``context`` show their context road users (without, the blueprint of before)."""
    if not rollouts:
        raise ValueError("recording_blueprint: no rollouts")
    tabs = rrb.Tabs(*(rollout_layout(p, frames, p in context) for p in rollouts), active_tab=0)
    # The first rollout's timeline is selected, so pressing play plays the first tab.
    return rrb.Blueprint(tabs, rrb.TimePanel(state="expanded", timeline=rollouts[0]), collapse_panels=True)
