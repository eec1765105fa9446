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


def replay_pair(models: Path, data: Path, pair_id: str | None, out: Path, seed: int = 0) -> str:
    """Render the fitted VMC from ``pair_id``'s start state (default: the first pair); returns a summary."""
    pol = load_run(models)
    population = load_population(models / "result.json")
    s = load_set(data)
    pair = s.by_id(pair_id) if pair_id else s.pairs[0]
    trace = run_episode(pol, seed=seed, start_state=pair.start_state(), population=population,
                        config=pol.sim_config)
    render_episode(trace, VIEWS, out=out)
    sim = ", ".join(k for k, v in trace.outcome.items() if v)
    return f"DUT pair {pair.pair_id}: real {real_first(pair)}; fitted {pol.variant.name}: {sim}"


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
                  "`python -m data.extract --source dut --per-vehicle 0 --out dut_all.csv` and pass "
                  "--data dut_all.csv", file=sys.stderr)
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
