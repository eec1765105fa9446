"""``python -m data.extract``: a reader's clips -> the paper's pipeline -> a canonical set.

    python -m data.extract --source dut|cqut|canonical [--root PATH] [--window 6] [--strict]
        [--per-vehicle 1] [--context] --out X.csv

The destination is checked before any work (a folder, ``sub/`` or an unwritable place is
refused), the stage counts are printed, and the set's two files are written as one unit.
The pipeline itself is :mod:`data.extraction.pipeline` (its stages :mod:`data.extraction.stages`, a
canonical set as input :mod:`data.extraction.canonical_input`); their public names are re-exported
here for the code written against this module.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from data.canonical.load import check_set_destination, context_path, load_set, write_set
from data.extraction.canonical_input import clips_from_set, restore_canonical_identity
from data.extraction.pipeline import ExtractionResult, extract_pairs, format_stages
from data.extraction.stages import ExtractionSettings
from data.extraction.tracks import IDENTITY, Clip, FrameMap, Track
from data.readers import cqut, dut

__all__ = [
    "IDENTITY",
    "Clip",
    "ExtractionResult",
    "ExtractionSettings",
    "FrameMap",
    "Track",
    "clips_from_set",
    "extract_pairs",
    "format_stages",
    "main",
    "restore_canonical_identity",
]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m data.extract", description=__doc__.split("\n")[0])
    ap.add_argument("--source", required=True, choices=["dut", "cqut", "canonical"])
    ap.add_argument("--root", default=None,
                    help="the upstream repository's data folder as it is: DUT's data/ (default "
                         "$PEDMUJOCO_DUT or ../shared/data/dut), CQUT-PVI's CQUT-PVI/ (default "
                         "$PEDMUJOCO_CQUT or ../shared/data/cqut); the canonical CSV for --source "
                         "canonical")
    ap.add_argument("--window", type=float, default=None,
                    help="synchronised window kept (s; default 6, CQUT 4: its events are short)")
    ap.add_argument("--strict", action="store_true",
                    help="the paper's one-to-one matching (default: relaxed crowd matching; "
                         "--source canonical pairs are already matched: always one-to-one)")
    ap.add_argument("--per-vehicle", type=int, default=1,
                    help="relaxed: pedestrians kept per vehicle (0 = all)")
    ap.add_argument("--context", action="store_true",
                    help="each pair also carries its context tracks, the other pedestrians and "
                         "vehicles of its clip over its time span, in X.context.csv (format v2; "
                         "without it the set is v1, as before). DUT, and canonical sets that "
                         "carry context: CQUT-PVI records one pedestrian and one vehicle per "
                         "event")
    ap.add_argument("--out", required=True, help="canonical CSV to write (meta.json beside it)")
    args = ap.parse_args(argv)
    if args.context and args.source == "cqut":
        print("error: --context: CQUT-PVI has no context tracks (each event records one "
              "pedestrian and one vehicle, no other road user)", file=sys.stderr)
        return 2
    try:
        check_set_destination(args.out)  # before any work: a folder or read-only --out
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.source == "cqut":
        return cqut.main(args.root, args.window, args.out)
    args.window = 6.0 if args.window is None else args.window
    try:
        if args.source == "dut":
            res = extract_pairs(dut.load_clips(args.root), strict=args.strict,
                                window_s=args.window, per_vehicle=args.per_vehicle or None,
                                context=args.context)
        else:
            if not args.root:
                ap.error("--source canonical needs --root PATH.csv")
            src = load_set(args.root, context=args.context)
            if args.context and not src.has_context:
                raise ValueError(f"{args.root}: --context: this set carries no context tracks "
                                 "(format v1), so there are none to re-window; an empty "
                                 "context would claim that its pairs were alone")
            # Each input pair holds one pedestrian and one vehicle that were already
            # matched: the one-to-one rule keeps every pair that still links. Relaxed
            # matching would ask again whether the pedestrian crosses inside the already
            # truncated window, and the parked-vehicle test whether the vehicle moves in
            # it: both drop pairs where the vehicle yields (DUT: 2 of 6).
            args.strict = True
            res = restore_canonical_identity(
                extract_pairs(clips_from_set(src), strict=True, window_s=args.window,
                              parked_speed=0.0, context=args.context), src)
        write_set(res.set, args.out)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    mode = ("matched pairs" if args.source == "canonical"
            else "strict" if args.strict else "relaxed")
    print(f"{args.source} ({mode}, window {args.window} s): {format_stages(res.stages)}")
    print(f"wrote {len(res.set)} pairs to {args.out}")
    if args.context:
        tracks = sum(p.context.n_tracks for p in res.set if p.context is not None)
        print(f"with {tracks} context tracks in {context_path(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
