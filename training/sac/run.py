"""``python -m training.sac --variant VMC``: SAC training of the pedestrian and the driver at once.

The command line only: it parses the options (``training.settings.config.build_parser``),
starts or resumes the run through the library (:mod:`training.sac.launch`), trains it and
prints where it stopped. ``--resume DIR`` continues a run as if it had not stopped.
The library's names stay importable from here for the scripts that import them from this
module (``from training.sac.run import start_run``); the project imports them from
:mod:`training.sac.launch`.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from training.runfolder.run_dir import RunError
from training.sac.launch import Trainer, resume_run, start_run, train
from training.settings.config import build_parser, config_from_args, explicit_overrides

__all__ = ["RunError", "Trainer", "main", "resume_run", "start_run", "train"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        if ns.resume:
            if ns.preset:
                raise RunError("--preset cannot be combined with --resume (the run's settings hold)")
            if ns.out and Path(ns.out).resolve() != Path(ns.resume).resolve():
                raise RunError("--out and --resume name different folders; --resume continues in place")
            tr = resume_run(Path(ns.resume), explicit_overrides(ns), progress=not ns.no_progress)
        else:
            cfg = config_from_args(ns)
            tr = start_run(cfg, Path(ns.out) if ns.out else None, progress=not ns.no_progress)
    except ValueError as e:  # RunError, setting validation, data validation
        print(f"error: {e}", file=sys.stderr)
        return 2
    # SIGTERM (kill) and SIGINT stop at the loop's safe point with a checkpoint (Trainer.run).
    reason = tr.run()
    last = tr.eval_rows[-1] if tr.eval_rows else None
    print(f"{tr.out}: stopped ({reason}) at {tr.env_steps} steps, {tr.grad_steps()} gradient steps "
          f"per agent, {tr.wall_s:.0f} s of training"
          + (f"; last evaluation success {last['success_rate']:.3f}, collisions "
             f"{last['collision_rate']:.3f}" if last else ""))
    if reason == "interrupted":
        print(f"continue with: python -m training.sac --resume {tr.out}", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
