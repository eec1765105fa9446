"""rerun recordings of rollouts: one timeline per rollout, truth beside belief.

Why rerun: a rollout is a time series of many linked quantities (two paths, two
beliefs with their uncertainty, a gaze ray, actions, reward terms), and scrubbing
one timeline while seeing all of them in 3D and as plots is how one spots, say, a
pedestrian who stepped out while the belief of the vehicle was still wide.

Layout (entity paths; ``R`` = ``rollout_000``, ``rollout_001``, ...; the timeline
of rollout ``R`` is also called ``R`` and holds simulation time in seconds):

- ``world/site/*`` (static): road, lane edges, zebra, kerbs, crossing point.
- ``R/pedestrian/true``, ``R/pedestrian/path``, ``R/vehicle/true``, ``R/vehicle/path``:
  true states (3D, crossing frame, metres) and the path so far.
- ``R/pedestrian/belief_of_vehicle`` (translucent box at the belief mean) and
  ``.../interval_2sd`` (segment mean +- 2 sd of the vehicle centre x);
  ``R/vehicle/belief_of_pedestrian``: ellipsoid with 2-sd half-axes.
- ``R/pedestrian/gaze_ray``: arrow from the eye along heading + gaze.
- ``R/plots/...``: scalars per step - beliefs (true, mean, sd), gaze and eccentricity,
  actions (logged at the state they were taken in), reward terms (at the state they
  were received in).
- ``R/params`` (static): individual non-policy parameters, population, outcome.
- ``R/pedestrian/eye``, ``R/driver/eye`` (optional): rendered egocentric frames.
- ``R/context/pedestrian_<j>``, ``R/context/vehicle_<j>`` (episodes with context): the j-th
  replayed pedestrian (a sphere of the body's radius) or vehicle (a box at its heading) of the
  trace, one row per state where it exists, cleared at the state where it vanishes.

Open with ``rerun OUT.rrd``: it opens with the blueprint of :mod:`pedmujoco.views.record_layout`
(top-down view, gaze view, speeds, beliefs with their sd, reward terms; a tab per rollout).
Read back offline with ``rerun rrd print OUT.rrd``.

The command line that loads a run and records it is ``python -m training.views record``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from pedmujoco.humans.vision import eccentricity_deg
from pedmujoco.tools.atomic import atomic_path
from pedmujoco.views.gl import render_safely
from pedmujoco.views.record_layout import recording_blueprint
from pedmujoco.views.render import BELIEF_SD_MULT, GAZE_RAY_LENGTH, EpisodeRenderer  # the views draw alike
from pedmujoco.views.trace import EpisodeTrace
from pedmujoco.world.context import KIND_PED, KIND_VEH
from pedmujoco.world.scene import CONTEXT_RGBA

APPLICATION_ID = "pedmujoco"
FRAME_WIDTH, FRAME_HEIGHT = 160, 120  # px, egocentric frames (small: they dominate file size)
_PED_COLOUR = (242, 191, 26)
_VEH_COLOUR = (38, 89, 217)
_BELIEF_VEH_COLOUR = (255, 140, 0, 90)
_BELIEF_PED_COLOUR = (217, 26, 217, 90)
_GAZE_COLOUR = (230, 26, 26)


_CONTEXT_COLOUR = {k: tuple(round(255 * c) for c in rgba[:3]) for k, rgba in CONTEXT_RGBA.items()}
CONTEXT_ENTITY = {KIND_PED: "pedestrian", KIND_VEH: "vehicle"}
"""Kind code -> the name of its context entities, ``R/context/<name>_<j>`` (j: the j-th of
its kind in the trace, as the rendered scene's body ``context_<ped|veh>_<j>``)."""


def rollout_name(i: int) -> str:
    """Entity prefix and timeline name of rollout ``i``."""
    return f"rollout_{i:03d}"


def _log_site(rec: rr.RecordingStream, trace: EpisodeTrace) -> None:
    g = trace.config.geometry
    half = g.road_length / 2
    road_mid = (g.kerb_far_y + g.kerb_near_y) / 2
    road_half = (g.kerb_far_y - g.kerb_near_y) / 2
    rec.log("world/site/road", rr.Boxes3D(centers=[[0, road_mid, -0.01]],
                                          half_sizes=[[half, road_half, 0.01]],
                                          colors=[(56, 56, 61)], fill_mode="solid"), static=True)
    rec.log("world/site/lane_edges", rr.LineStrips3D(
        [[[-half, g.lane_near_y, 0], [half, g.lane_near_y, 0]],
         [[-half, g.lane_far_y, 0], [half, g.lane_far_y, 0]]], colors=[(240, 240, 240)]), static=True)
    zx = g.crossing_width / 2
    rec.log("world/site/zebra", rr.Boxes3D(centers=[[0, road_mid, 0.0]], half_sizes=[[zx, road_half, 0.005]],
                                           colors=[(240, 240, 240, 120)], fill_mode="solid"), static=True)
    rec.log("world/site/kerbs", rr.LineStrips3D(
        [[[-half, g.kerb_near_y, 0.15], [half, g.kerb_near_y, 0.15]],
         [[-half, g.kerb_far_y, 0.15], [half, g.kerb_far_y, 0.15]]], colors=[(150, 150, 150)]), static=True)
    rec.log("world/site/crossing_point", rr.Points3D([[0, 0, 0]], radii=[0.15], colors=[(255, 0, 0)]),
            static=True)


def _params_markdown(trace: EpisodeTrace) -> str:
    lines = [f"**variant** {trace.variant}, seed {trace.seed}, dt {trace.dt} s, {trace.n_steps} steps",
             "", "| parameter | individual | population mu | population sigma |", "|---|---|---|---|"]
    for p, v in trace.params.items():
        lines.append(f"| {p} | {v:.4g} | {trace.population_mu[p]:.4g} | {trace.population_sigma[p]:.4g} |")
    s = trace.start
    lines += ["", "**start** " + ", ".join(f"{k} = {v:.3g}" for k, v in s._asdict().items()),
              "", "**outcome** " + ", ".join(k for k, v in trace.outcome.items() if v),
              f"; return pedestrian {trace.ped_return():.2f}, vehicle {trace.veh_return():.2f}"]
    return "\n".join(lines)


def context_entities(trace: EpisodeTrace) -> list[str]:
    """The entity (below the rollout's prefix) of each context track of ``trace``, in its order."""
    if trace.context is None:
        return []
    rank = {KIND_PED: 0, KIND_VEH: 0}
    out = []
    for k in trace.context.kind.tolist():
        out.append(f"context/{CONTEXT_ENTITY[k]}_{rank[k]:03d}")
        rank[k] += 1
    return out


def _log_context(rec: rr.RecordingStream, trace: EpisodeTrace, paths: list[str], k: int) -> None:
    """The context bodies at state ``k``: each that exists, where it is; each that has just
    vanished cleared (latest-at would otherwise keep showing it where it was last)."""
    c, d = trace.context, trace.config.dims
    if c is None:
        return
    for j, path in enumerate(paths):
        if not c.valid[k, j]:
            if k and c.valid[k - 1, j]:
                rec.log(path, rr.Clear(recursive=False))
            continue
        x, y = (float(a) for a in c.pos[k, j])
        if c.kind[j] == KIND_PED:
            rec.log(path, rr.Points3D([[x, y, d.ped_height / 2]], radii=[d.ped_radius],
                                      colors=[_CONTEXT_COLOUR[KIND_PED]]))
        else:
            rec.log(path, rr.Boxes3D(
                centers=[[x, y, d.veh_height / 2]], half_sizes=[[d.veh_length / 2, d.veh_width / 2,
                                                                 d.veh_height / 2]],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=float(c.heading[k, j]))],
                colors=[_CONTEXT_COLOUR[KIND_VEH]], fill_mode="solid"))


def _log_rollout(rec: rr.RecordingStream, trace: EpisodeTrace, i: int,
                 frames: dict[str, list[np.ndarray]] | None) -> None:
    p = rollout_name(i)
    d = trace.config.dims
    rec.reset_time()  # times are sticky: without this, rollout i would also sit on rollout i-1's timeline
    rec.log(f"{p}/params", rr.TextDocument(_params_markdown(trace), media_type="text/markdown"), static=True)
    values = {f"individual_{k}": v for k, v in trace.params.items()}
    values.update({f"mu_{k}": v for k, v in trace.population_mu.items()})
    values.update({f"sigma_{k}": v for k, v in trace.population_sigma.items()})
    rec.log(f"{p}/params/values", rr.AnyValues(**values), static=True)  # type: ignore[arg-type]
    half_sizes = [[d.veh_length / 2, d.veh_width / 2, d.veh_height / 2]]
    ped_xy = np.stack([trace.ped_x, trace.ped_y], -1)
    veh_xy = np.stack([trace.veh_x, trace.veh_y], -1)
    gaze_heading = trace.gaze_heading()
    ecc = eccentricity_deg(trace.ped_x, trace.ped_y, gaze_heading, trace.veh_x, trace.veh_y)
    a_names = ["speed_mps", "turn_deg"] + (["gaze_deg"] if trace.ped_action.shape[1] > 2 else [])
    ctx_paths = [f"{p}/{e}" for e in context_entities(trace)]
    for k in range(trace.n_steps + 1):
        rec.set_time(p, duration=float(trace.t[k]))
        # True states and paths.
        rec.log(f"{p}/pedestrian/true", rr.Points3D([[*ped_xy[k], d.ped_height / 2]], radii=[d.ped_radius],
                                                    colors=[_PED_COLOUR]))
        rec.log(f"{p}/pedestrian/path", rr.LineStrips3D([np.c_[ped_xy[: k + 1], np.full(k + 1, 0.02)]],
                                                        colors=[_PED_COLOUR]))
        rec.log(f"{p}/vehicle/true", rr.Boxes3D(centers=[[*veh_xy[k], d.veh_height / 2]],
                                                half_sizes=half_sizes, colors=[_VEH_COLOUR],
                                                fill_mode="solid"))
        rec.log(f"{p}/vehicle/path", rr.LineStrips3D([np.c_[veh_xy[: k + 1], np.full(k + 1, 0.02)]],
                                                     colors=[_VEH_COLOUR]))
        _log_context(rec, trace, ctx_paths, k)
        # Pedestrian's belief of the vehicle (centre x; the vehicle keeps y = lane centre).
        mean, sd = float(trace.veh_x_est[k]), math.sqrt(max(float(trace.veh_x_var[k]), 0.0))
        rec.log(f"{p}/pedestrian/belief_of_vehicle", rr.Boxes3D(
            centers=[[mean, veh_xy[k, 1], d.veh_height / 2]], half_sizes=half_sizes,
            colors=[_BELIEF_VEH_COLOUR]))
        rec.log(f"{p}/pedestrian/belief_of_vehicle/interval_2sd", rr.LineStrips3D(
            [[[mean - BELIEF_SD_MULT * sd, veh_xy[k, 1], 0.05],
              [mean + BELIEF_SD_MULT * sd, veh_xy[k, 1], 0.05]]],
            colors=[_BELIEF_VEH_COLOUR[:3]], radii=[0.1]))
        # Driver's belief of the pedestrian.
        sx, sy = (BELIEF_SD_MULT * math.sqrt(max(float(v), 0.0)) for v in trace.ped_var[k, :2])
        rec.log(f"{p}/vehicle/belief_of_pedestrian", rr.Ellipsoids3D(
            centers=[[trace.ped_est[k, 0], trace.ped_est[k, 1], 0.05]],
            half_sizes=[[max(sx, 0.01), max(sy, 0.01), 0.05]], colors=[_BELIEF_PED_COLOUR]))
        # Gaze ray from the eye.
        gh = float(gaze_heading[k])
        rec.log(f"{p}/pedestrian/gaze_ray", rr.Arrows3D(
            origins=[[*ped_xy[k], d.ped_eye_height]],
            vectors=[[GAZE_RAY_LENGTH * math.sin(gh), GAZE_RAY_LENGTH * math.cos(gh), 0.0]],
            colors=[_GAZE_COLOUR], radii=[0.05]))
        # Scalars.
        plots = {
            "belief/veh_x_true_m": trace.veh_x[k], "belief/veh_x_mean_m": mean, "belief/veh_x_sd_m": sd,
            "belief/veh_speed_true_mps": trace.veh_speed[k],
            "belief/veh_speed_mean_mps": trace.veh_speed_est[k],
            "belief/veh_speed_sd_mps": math.sqrt(max(float(trace.veh_speed_var[k]), 0.0)),
            "belief/ped_x_true_m": trace.ped_x[k], "belief/ped_x_mean_m": trace.ped_est[k, 0],
            "belief/ped_x_sd_m": math.sqrt(max(float(trace.ped_var[k, 0]), 0.0)),
            "belief/ped_y_true_m": trace.ped_y[k], "belief/ped_y_mean_m": trace.ped_est[k, 1],
            "belief/ped_y_sd_m": math.sqrt(max(float(trace.ped_var[k, 1]), 0.0)),
            "gaze/gaze_deg": math.degrees(trace.gaze[k]), "gaze/eccentricity_deg": ecc[k],
            "state/ped_speed_mps": trace.ped_speed[k], "state/veh_speed_mps": trace.veh_speed[k],
            "state/veh_accel_mps2": trace.veh_accel[k],
        }
        if k < trace.n_steps:
            a = trace.ped_action[k]
            vals = [a[0], math.degrees(a[1])] + ([math.degrees(a[2])] if len(a) > 2 else [])
            for name, v in zip(a_names, vals, strict=True):
                plots[f"actions/pedestrian/{name}"] = v
            plots["actions/vehicle/target_accel_mps2"] = trace.veh_action[k, 0]
        if k > 0:
            for term, arr in trace.ped_terms.items():
                plots[f"reward/pedestrian/{term}"] = arr[k - 1]
            for term, arr in trace.veh_terms.items():
                plots[f"reward/vehicle/{term}"] = arr[k - 1]
        for name, v in plots.items():
            if np.isfinite(v):  # an agent that has left has NaN actions: nothing to plot
                rec.log(f"{p}/plots/{name}", rr.Scalars(float(v)))
        if frames is not None:
            for view, imgs in frames.items():
                rec.log(f"{p}/{view}/eye", rr.Image(imgs[k]).compress(jpeg_quality=80))


def _egocentric_frames(trace: EpisodeTrace) -> dict[str, list[np.ndarray]]:
    with EpisodeRenderer(trace, FRAME_WIDTH, FRAME_HEIGHT) as r:
        return {agent: [r.view(k, agent) for k in range(trace.n_steps + 1)]
                for agent in ("pedestrian", "driver")}


def record_rollouts(traces: Sequence[EpisodeTrace], rrd_path: str | os.PathLike[str],
                    frames: bool = False, recording_name: str | None = None) -> Path:
    """Write ``traces`` to one .rrd file (temporary file, then rename); returns the path.

    With ``frames=True`` the pedestrian's and driver's rendered views are added; when
    rendering is not possible (no GL) that warns once and the recording is written
    without them, so training's ``--rerun`` never fails for want of a GPU or display.
    """
    if not traces:
        raise ValueError("record_rollouts: no traces given")
    out = Path(rrd_path)
    with atomic_path(out) as tmp:
        rendered: list[dict[str, list[np.ndarray]] | None] = [None] * len(traces)
        if frames:
            rendered = [render_safely(_egocentric_frames, t) for t in traces]
        with_frames = all(r is not None for r in rendered)
        rec = rr.RecordingStream(APPLICATION_ID)
        # The layout the viewer opens with (pedmujoco.views.record_layout), in the same file.
        rec.save(str(tmp), default_blueprint=recording_blueprint(
            [rollout_name(i) for i in range(len(traces))], frames=with_frames,
            context=[rollout_name(i) for i, t in enumerate(traces) if t.context is not None]))
        if recording_name:
            rec.send_recording_name(recording_name)
        _log_site(rec, traces[0])
        for i, (trace, fr) in enumerate(zip(traces, rendered, strict=True)):
            _log_rollout(rec, trace, i, fr)
        rec.flush()
        rec.disconnect()
    return out
