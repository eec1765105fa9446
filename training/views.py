"""``python -m training.views render|record``: load a run (or a demo policy), simulate, render or record.

Why here and not in ``pedmujoco``: loading a trained run is training's business
(:func:`training.loader.load_run`), and the simulator may not import the layers above
it (docs/architecture.md). The library functions stay in the core and take a
``JointPolicy``-driven :class:`~pedmujoco.envs.episode.EpisodeTrace`:
:func:`pedmujoco.views.render.render_episode` and :func:`pedmujoco.views.record.record_rollouts`.

CLI::

    python -m training.views render --run RUN_DIR [--data PATH --pair ID [--no-context] | --seed S] \
        [--views top,pedestrian,driver] --out EPISODE.mp4   (or --frames DIR)
    python -m training.views record --run RUN_DIR [--data PATH --pair ID [--no-context] | --seed S] \
        [--rollouts N] [--frames] --rrd OUT.rrd
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from data.canonical.format import Pair
from data.canonical.load import load_set
from data.derived.segment_context import segment_replay
from pedmujoco.envs.episode import EpisodeTrace, run_episode
from pedmujoco.envs.policy import JointPolicy
from pedmujoco.sim.batch import SimConfig
from pedmujoco.tools.destinations import DestinationError, check_new_or_empty_dir, check_writable
from pedmujoco.views.gl import DEFAULT_HEIGHT, DEFAULT_WIDTH, GLUnavailable, make_renderer
from pedmujoco.views.image_io import write_png
from pedmujoco.views.record import record_rollouts
from pedmujoco.views.render import VIEWS, EpisodeRenderer, parse_views, render_episode
from pedmujoco.world.geometry import SiteGeometry
from pedmujoco.world.scene import CrossingScene
from training.loader import load_policy


def add_episode_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments that choose the policy and the episode (shared by render and record)."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", type=Path, help="training run folder (loaded by training.loader.load_run)")
    src.add_argument("--demo-policy", choices=("constant", "random"),
                     help="no trained run: a ConstantPolicy (walk straight, keep speed) or RandomPolicy")
    p.add_argument("--variant", default=None, help="variant for --demo-policy (default VMC)")
    p.add_argument("--data", type=Path, help="canonical data set (CSV); with --pair, the start state")
    p.add_argument("--pair", help="pair_id in --data whose first sample is the start state; a set "
                   "with context (format v2) replays the pair's other road users too")
    p.add_argument("--no-context", action="store_true",
                   help="with --data --pair: replay the pair alone, without its context tracks")
    p.add_argument("--seed", type=int, default=None,
                   help="episode seed (population, parameters, noise; start state if no --data). "
                        "Default 0")


def policy_from_args(args: argparse.Namespace) -> JointPolicy:
    """The run's policies (``--run``) or a demo policy (``--demo-policy``)."""
    if args.run is not None:
        if not args.run.is_dir():
            raise SystemExit(f"--run {args.run}: not a directory")
        return load_policy(args.run)
    return load_policy(f"{args.demo_policy}:{args.variant or 'VMC'}",
                       seed=args.seed if args.seed is not None else 0)


def pair_from_args(args: argparse.Namespace) -> tuple[Pair | None, SiteGeometry | None]:
    """The pair of ``--data PATH --pair ID`` (its context dropped with ``--no-context``) and
    the data set's site."""
    if (args.data is None) != (args.pair is None):
        raise SystemExit("--data and --pair go together")
    if args.data is None:
        return None, None
    try:
        s = load_set(args.data, context=not args.no_context)
        pair = s.by_id(args.pair)
    except (KeyError, ValueError, OSError) as e:
        raise SystemExit(f"--data {args.data} --pair {args.pair}: {e}") from e
    return pair, s.site


def episodes_from_args(args: argparse.Namespace, n: int = 1) -> list[EpisodeTrace]:
    """``n`` episodes (seeds seed, seed + 1, ...) of the chosen policy.

    The simulation settings are the run's own (``policy.sim_config``: its dt, site,
    rewards), so the episode is the one the policy was trained in; a demo policy on
    ``--data`` gets the data set's site.
    """
    policy = policy_from_args(args)
    if args.run is None and args.variant is not None and policy.variant.name != args.variant:
        raise SystemExit(f"--variant {args.variant} does not match the policy")
    pair, site = pair_from_args(args)
    config = getattr(policy, "sim_config", None)
    if config is None:
        config = SimConfig(dt=policy.dt) if site is None else replace(SimConfig(dt=policy.dt), geometry=site)
    start = None if pair is None else pair.start_state()
    # The pair's crowd from its start (data.derived.segment_context, as training and fitting
    # replay it): shown and colliding; observed only by a driver trained with context_k > 0.
    crowd = None if pair is None or pair.context is None else segment_replay(pair, 0, config.dt,
                                                                              config.max_steps + 1)
    seed = args.seed if args.seed is not None else 0
    return [run_episode(policy, seed=seed + i, start_state=start, config=config, context=crowd)
            for i in range(n)]


def _add_render_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render an episode to an mp4, PNG frames or one still")
    add_episode_arguments(p)
    p.add_argument("--views", default="top,pedestrian,driver", help="comma list of " + ", ".join(VIEWS))
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", type=Path, help="mp4 file to write")
    out.add_argument("--frames", type=Path, help="directory of PNG frames to write instead")
    p.add_argument("--still", type=int, default=None,
                   help="write only state K as one PNG to --out (e.g. the docs image)")
    p.add_argument("--width", type=int, default=DEFAULT_WIDTH, help="px per view")
    p.add_argument("--height", type=int, default=DEFAULT_HEIGHT, help="px per view")


def _add_record_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record rollouts to a rerun .rrd file")
    add_episode_arguments(p)
    p.add_argument("--rollouts", type=int, default=1,
                   help="number of rollouts (seeds S, S+1, ...), each on its own timeline")
    p.add_argument("--frames", action="store_true", help="add rendered pedestrian and driver views")
    p.add_argument("--rrd", type=Path, required=True, help="output .rrd file")


def check_gl() -> None:
    """Create and free one small offscreen renderer; :class:`GLUnavailable` when there is no GL."""
    make_renderer(CrossingScene().model, 16, 16).close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m training.views", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    _add_render_parser(sub)
    _add_record_parser(sub)
    return p


def _render(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    try:
        views = parse_views(args.views)
    except ValueError as e:
        p.error(str(e))
    if args.still is not None and args.out is None:
        p.error("--still writes one PNG to --out")
    try:  # before any work: an output folder must be new or empty, and its place writable
        if args.frames is not None:
            check_new_or_empty_dir(args.frames, "--frames")
            check_writable(args.frames, "--frames")
        else:
            if args.out.is_dir():
                raise DestinationError(f"--out {args.out}: is a folder; name the file to write "
                                       "(or use --frames DIR for PNG frames)")
            check_writable(args.out, "--out")
    except DestinationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    trace = episodes_from_args(args)[0]
    try:
        if args.still is not None:
            k = min(max(args.still, 0), trace.n_steps)
            with EpisodeRenderer(trace, args.width, args.height) as r:
                write_png(r.frame(k, views), args.out)
            n = 1
        else:
            n = render_episode(trace, views, out=args.out, frames_dir=args.frames,
                               width=args.width, height=args.height)
    except GLUnavailable as e:
        print(f"training.views render: {e}", file=sys.stderr)
        return 2
    target = args.out if args.out is not None else args.frames
    print(f"wrote {n} frame(s) of a {trace.n_steps}-step {trace.variant} episode "
          f"({', '.join(f'{k}={v}' for k, v in trace.outcome.items() if v)}) to {target}")
    return 0


def _record(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.rollouts < 1:
        p.error("--rollouts must be >= 1")
    try:
        if args.rrd.is_dir():
            raise DestinationError(f"--rrd {args.rrd}: is a folder; name the .rrd file to write")
        check_writable(args.rrd, "--rrd")
    except DestinationError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.frames:  # asked for frames it cannot make: fail, not a recording without them
        try:
            check_gl()
        except GLUnavailable as e:
            print(f"error: --frames: {e}; nothing was written (drop --frames to record without "
                  "the rendered views)", file=sys.stderr)
            return 2
    traces = episodes_from_args(args, n=args.rollouts)
    out = record_rollouts(traces, args.rrd, frames=args.frames)
    print(f"wrote {len(traces)} rollout(s), {sum(t.n_steps + 1 for t in traces)} states, to {out}; "
          f"open with: rerun {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    return _render(p, args) if args.command == "render" else _record(p, args)


if __name__ == "__main__":
    raise SystemExit(main())
