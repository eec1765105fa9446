"""``make demo``, last part: one real DUT pair replayed against the fitted VMC, rendered.

Why in ``fitting``: the fitted population is a fit result (``result.json``, read by
:func:`fitting.evaluate.load_population`), and fitting is the top layer. The committed
models are ``models/dut/VMC/`` (a training run: ``config.json``, ``pedestrian.zip``,
``vehicle.zip``) with the fit's ``result.json`` in it. "Replayed against" means: the
trained pair starts from the real pair's first sample, on the data set's site, with
its parameters drawn from the fitted population, and the render shows what the model
does where the real pedestrian and driver were (the real outcome is printed beside the
simulated one). Without the models the command says so and succeeds: ``make demo``
must work on a fresh clone.

When the data set carries context (format v2, ``python -m data.extract ... --context``), the
pair's crowd is replayed around the two agents: every other pedestrian and vehicle of its clip
follows its log, is drawn in the views and can be hit by the vehicle (which ends the episode).
The committed models were trained without context (``context_k`` 0), so their driver does not
observe the crowd (docs/views.md "Context road users").
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from data.canonical.load import load_set
from fitting.evaluation.models import load_population
from pedmujoco.envs.episode import run_episode
from pedmujoco.views.gl import GLUnavailable
from pedmujoco.views.render import render_episode
from pedmujoco.world.context import ContextReplay, replay_from_samples
from training.loader import load_run

DEFAULT_MODELS = Path("models") / "dut" / "VMC"
DEFAULT_OUT = Path("demo") / "dut_pair.mp4"
VIEWS = ("top", "pedestrian")


def committed_models(models: Path) -> bool:
    """A run folder with its config.json and a fit result.json."""
    return (models / "config.json").is_file() and (models / "result.json").is_file()


def real_first(pair) -> str:  # type: ignore[no-untyped-def]
    """Who crossed the crossing point first in the real pair (pedestrian y >= 0, vehicle x <= 0)."""
    tp = next((t for t, y in zip(pair.t, pair.ped_y, strict=True) if y >= 0.0), None)
    tv = next((t for t, x in zip(pair.t, pair.veh_x, strict=True) if x <= 0.0), None)
    if tp is None and tv is None:
        return "neither crossed in the window"
    if tv is None or (tp is not None and tp < tv):
        return "pedestrian first"
    return "vehicle first"


def pair_crowd(pair, dt: float, n_steps: int) -> ContextReplay | None:  # type: ignore[no-untyped-def]
    """The pair's context tracks on the simulator's grid (``n_steps`` steps of ``dt`` s from the
    pair's start); None for a pair without context (a format v1 set)."""
    c = pair.context
    if c is None:
        return None
    return replay_from_samples(c.track_id, c.kind, c.t, c.x, c.y, c.speed, c.heading, dt, n_steps)


def replay_pair(models: Path, data: Path, pair_id: str | None, out: Path, seed: int = 0) -> str:
    """Render the fitted VMC from ``pair_id``'s start state (default: the first pair), with the
    pair's crowd when the set has context; returns a summary."""
    pol = load_run(models)
    population = load_population(models / "result.json")
    s = load_set(data)
    pair = s.by_id(pair_id) if pair_id else s.pairs[0]
    cfg = pol.sim_config
    crowd = pair_crowd(pair, cfg.dt, cfg.max_steps + 1)
    trace = run_episode(pol, seed=seed, start_state=pair.start_state(), population=population,
                        config=cfg, context=crowd)
    render_episode(trace, VIEWS, out=out)
    sim = ", ".join(k for k, v in trace.outcome.items() if v)
    summary = f"DUT pair {pair.pair_id}: real {real_first(pair)}; fitted {pol.variant.name}: {sim}"
    if crowd is not None:
        observed = f"observed K = {cfg.context_k}" if cfg.context_k else "not observed by the driver (K = 0)"
        summary += (f"\ncrowd replayed: {crowd.n_peds} pedestrians, {crowd.n_tracks - crowd.n_peds} "
                    f"vehicles from the data set's context, shown and colliding, {observed}")
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fitting.demo_replay", description=__doc__.split("\n")[0])
    p.add_argument("--models", type=Path, default=DEFAULT_MODELS,
                   help="run folder with the fit's result.json")
    p.add_argument("--data", type=Path, default=None,
                   help="canonical DUT set (default: the one the run was trained on, from its config.json)")
    p.add_argument("--pair", default=None, help="pair_id (default: the first pair)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    a = p.parse_args(argv)
    if not committed_models(a.models):
        print(f"no committed DUT models in {a.models} (config.json and result.json): "
              "skipping the real-pair replay")
        return 0
    data = a.data
    if data is None:
        info = load_run(a.models).config.get("data") or {}
        if not info.get("path"):
            print(f"error: {a.models}/config.json names no data set; pass --data", file=sys.stderr)
            return 2
        data = Path(info["path"])
        if not data.is_file():
            print(f"error: {a.models} was trained on {data}, which is not here; extract it with "
                  "`python -m data.extract --source dut --per-vehicle 0 --context --out dut_all.csv` "
                  "and pass --data dut_all.csv", file=sys.stderr)
            return 2
    try:
        summary = replay_pair(a.models, data, a.pair, a.out)
    except GLUnavailable as e:
        print(f"fitting.demo_replay: {e}", file=sys.stderr)
        return 2
    except (KeyError, ValueError, OSError) as e:
        print(f"error: {a.models}, --data {data}: {e}", file=sys.stderr)
        return 2
    print(f"{summary}\nreal DUT pair replayed against the fitted VMC: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
