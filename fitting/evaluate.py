"""The paper's evaluation report: ``python -m fitting.evaluate``.

    python -m fitting.evaluate --data /tmp/dut.csv --model human=replay \\
        --model VMC=runs/vmc --fit VMC=runs/vmc_fit/result.json --model BC=runs/bc --out report/

For every model, ``--repeats`` (5) rollouts of every real pair, full length, from the
pair's observed start (paper, Results), scored against the real pairs:

- ``table.md`` / ``table.json``: the paper's Table 2 (composite NLL, ADE, FDE per
  model; ADE/FDE are the mean of the pedestrian's and the vehicle's, per-agent values
  in ``details``), per-feature NLL and KS, outcome shares, the Waymo-style reverse
  view, and the population each model was scored at;
- figures: ``distributions.png`` (four key metrics, KS per panel),
  ``distributions_all.png`` (every feature), ``trajectories.png`` (one pair per real
  outcome), ``trajectories_<model>.png`` (all pairs), ``speed_profiles.png``,
  ``gaze.png`` (models with gaze), ``target_accel.png`` (models with the driver low-pass).

Model specs (``--model NAME=SPEC``):

- ``replay``: the real data itself (ADE = FDE = 0; the best possible scores);
- a BC output folder (holds ``bc.json``; ``training.bc.load_bc``);
- a SAC run folder (``training.policy.load_run``); when NAME is a variant name
  (NC, MC, VC, VMC, ...) the run must be of that variant;
- ``constant:VARIANT`` / ``random:VARIANT``: built-in reference policies (smoke tests).

RL models are scored at a fixed population: ``--fit NAME=result.json`` (the fitter's
``{"best": {mu_nu_ped: ..}}``), else the midpoint of the paper's ranges.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from data.canonical import load_set
from data.extent import extent_warning
from data.sim_config import sim_config_for
from data.splits import Segment
from fitting import figures
from fitting.features import FEATURES, KEY_FEATURES, compute_features, states_from_pairs
from fitting.metrics import (
    OUTCOMES,
    RealReference,
    classify_outcomes,
    composite,
    displacement_errors,
    feature_nll,
    ks_statistics,
    outcome_shares,
    reverse_nll,
)
from fitting.rollout import Rollouts, full_segments, replay, rollout
from pedmujoco.atomic import atomic_write_text
from pedmujoco.destinations import check_out_folder
from pedmujoco.params import Population
from pedmujoco.policy import JointPolicy
from pedmujoco.sim_config import INITIAL_BELIEFS, SimConfig
from pedmujoco.variants import VARIANTS, get_variant
from training.policy import load_policy as load_any_policy
from training.run_dir import refuse_run_folder


class EvaluationError(ValueError):
    """Bad command-line input; the message names the model, file or argument."""


@dataclass
class ModelSpec:
    name: str
    spec: str
    policy: JointPolicy | None  # None = replay
    population: Population | None
    population_source: str
    warnings: list[str] = field(default_factory=list)


def _parse_pairs(items: Sequence[str], what: str) -> list[tuple[str, str]]:
    out = []
    for it in items:
        if "=" not in it:
            raise EvaluationError(f"--{what} {it!r}: expected NAME=VALUE")
        name, value = it.split("=", 1)
        if not name or not value:
            raise EvaluationError(f"--{what} {it!r}: expected NAME=VALUE")
        out.append((name, value))
    return out


def load_population(path: str | Path) -> Population:
    """A fit result (``{"best": {"mu_nu_ped": .., ...}}``) as a Population."""
    try:
        return Population.from_fit_result(path)
    except ValueError as e:
        raise EvaluationError(str(e)) from e


def load_policy(name: str, spec: str, data: Any) -> JointPolicy | None:
    """A JointPolicy for ``--model NAME=SPEC`` (None for ``replay``); see the module doc.

    Everything but ``replay`` goes through ``training.policy.load_policy``; a BC folder is
    simulated at the data set's site and dt, a run folder named after a variant must be
    that variant's. A run whose extent the data's start states leave is warned about."""
    if spec == "replay":
        return None
    try:
        policy = load_any_policy(spec, variant=name if name in VARIANTS else None,
                                 config=sim_config_for(data, float(data.dt), 1))
    except (OSError, KeyError, ValueError) as e:  # RunError is a ValueError
        raise EvaluationError(f"model {name}: {e}") from e
    ext_warn = policy_extent_warning(policy, data, f"model {name}")  # evaluation and fitting
    if ext_warn:
        print(ext_warn, file=sys.stderr)
    return policy


def policy_extent_warning(policy: Any, data: Any, who: str) -> str | None:
    """The warning when ``data``'s start states lie outside the extent ``policy`` (a trained
    run) was trained in: the numbers training's check gives (``data.extent``); None otherwise."""
    run_cfg = getattr(policy, "sim_config", None)
    if run_cfg is None or not hasattr(data, "pairs"):
        return None
    return extent_warning(data, run_cfg.extent, who)


def score(r: Rollouts, ref: RealReference, real_features: dict[str, np.ndarray],
          real_classes: list[str]) -> dict[str, Any]:
    """All scores of one model's rollouts (the ``table.json`` entry)."""
    n_seg = len(r.segments)
    feats = compute_features(r.states)
    nll = feature_nll(ref, feats, r.segment, n_seg)
    bounded = feature_nll(ref, feats, r.segment, n_seg, bounded=True)
    ks = ks_statistics(ref, feats)
    rev = reverse_nll(ref, feats, real_features, r.segment, n_seg)
    d = displacement_errors(r.states, r.real_states(), r.segment)
    classes = classify_outcomes(r.states)
    return {
        "NLL": composite(nll),
        "bounded_NLL": composite(bounded),
        "ADE": d.ade,
        "FDE": d.fde,
        "features": {f: {"NLL": nll[f], "bounded_NLL": bounded[f], "KS": ks[f]} for f in ref.features},
        "outcomes": outcome_shares(classes, real_classes, r.segment),
        "reverse": {"NLL": composite(rev), "likelihood": float(np.exp(-composite(rev))),
                    "features": rev},
        "details": {"ADE_ped": d.ade_ped, "ADE_veh": d.ade_veh, "FDE_ped": d.fde_ped,
                    "FDE_veh": d.fde_veh, "collision_share": float(np.mean(r.collided)),
                    "rollouts": r.n},
        "_features": feats,
    }


def _fmt(v: float) -> str:
    return "nan" if not np.isfinite(v) else f"{v:.2f}"


def table_markdown(models: dict[str, dict[str, Any]], real_outcomes: dict[str, float], meta: dict) -> str:
    names = list(models)
    head = "| Metric | " + " | ".join(names) + " |\n|---|" + "---|" * len(names) + "\n"
    lines = [f"# Evaluation on {meta['data']}", "",
             f"{meta['n_pairs']} pairs, {meta['repeats']} rollouts each, full length, seed {meta['seed']}, "
             f"{'deterministic' if meta['deterministic'] else 'stochastic'} policies.", "",
             "## Table 2: NLL, ADE, FDE", "", head.rstrip("\n")]
    for key, label in (("NLL", "NLL"), ("bounded_NLL", "bounded NLL"), ("ADE", "ADE (m)"),
                       ("FDE", "FDE (m)")):
        vals = [models[n][key] for n in names]
        best = np.nanargmin(vals) if np.any(np.isfinite(vals)) else -1
        cells = [f"**{_fmt(v)}**" if i == best else _fmt(v) for i, v in enumerate(vals)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "ADE/FDE: mean of the pedestrian's (Euclidean) and the vehicle's (along the road) "
              "errors; per-agent values in table.json `details`. NLL: composite (mean over the "
              f"{len(FEATURES)} features and the pairs) of the model's samples under the real data's KDE; "
              "bounded NLL: the same with the density floored 3 bandwidths past the real data's "
              "extremes (docs/fitting.md \"Bounded NLL\").",
              "", "Population each model was scored at:", ""]
    for n in names:
        lines.append(f"- {n} ({models[n]['variant']}): {models[n]['population_source']}")
    lines += ["", "## Per-feature NLL / bounded NLL / KS", "", head.rstrip("\n")]
    for f in FEATURES:
        cells = [" / ".join(_fmt(models[n]["features"][f][k]) for k in ("NLL", "bounded_NLL", "KS"))
                 for n in names]
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    lines += ["", "## Outcomes (share of rollouts)", "",
              "| Outcome | real | " + " | ".join(names) + " |",
              "|---|---|" + "---|" * len(names)]
    for o in (*OUTCOMES, "agreement"):
        real = _fmt(real_outcomes.get(o, np.nan)) if o != "agreement" else "1.00"
        lines.append(f"| {o} | {real} | " + " | ".join(_fmt(models[n]['outcomes'][o]) for n in names) + " |")
    lines.append("| collision | 0.00 | " + " | ".join(
        _fmt(models[n]["details"]["collision_share"]) for n in names) + " |")
    lines += ["", "Rule (fitting/metrics.py `classify_outcomes`): who first passes the conflict point "
              "(pedestrian y = 0, vehicle centre x = 0); the vehicle yielded if its speed fell to "
              "<= max(0.75 x start speed, 0.5 m/s) before the pedestrian crossed.", "",
              "## Reverse view (Waymo sim-agents style)", "",
              "Real values under a per-pair histogram of the model's samples (20 bins over the real "
              "range widened by 10 % per side, pseudocount 0.1): NLL (nats, >= 0) and likelihood "
              "exp(-NLL).", "", head.rstrip("\n")]
    lines.append("| composite NLL | " + " | ".join(_fmt(models[n]["reverse"]["NLL"]) for n in names) + " |")
    lines.append("| likelihood | " + " | ".join(_fmt(models[n]["reverse"]["likelihood"])
                                             for n in names) + " |")
    for f in FEATURES:
        lines.append(f"| {f} | " + " | ".join(_fmt(models[n]["reverse"]["features"][f])
                                              for n in names) + " |")
    return "\n".join(lines) + "\n"


def representative_rows(real_classes: list[str]) -> tuple[list[int], list[str]]:
    """One pair per real outcome class (the paper's three interaction types), in rule order."""
    rows, labels = [], []
    for o in OUTCOMES[:3]:
        if o in real_classes:
            i = real_classes.index(o)
            rows.append(i)
            labels.append(f"{o}")
    if not rows:
        rows, labels = [0], [real_classes[0]]
    return rows, labels


def evaluate(data: Any, specs: list[ModelSpec], out: Path, repeats: int = 5, seed: int = 0,
             deterministic: bool = False, make_figures: bool = True, data_path: str = "",
             initial_belief: str | None = None) -> dict:
    """Roll out, score and write the report; returns the table.json document.
    ``initial_belief``: ``SimConfig.initial_belief`` of the rollouts (docs/environment.md);
    None = each run's own, the one it was trained with (a model is scored as it learnt)."""
    segs: list[Segment] = full_segments(data)
    real_states = states_from_pairs(segs)
    real_features = compute_features(real_states)
    ref = RealReference.fit(real_features)
    real_classes = classify_outcomes(real_states)
    real_outcomes = outcome_shares(real_classes)
    models: dict[str, dict[str, Any]] = {}
    rolls: dict[str, Rollouts] = {}
    feats_by_model: dict[str, dict[str, np.ndarray]] = {}
    beliefs: dict[str, str] = {}  # model -> the initial belief its rollouts started from
    for m in specs:
        if m.policy is None:
            r = replay(segs, repeats)
            variant = "human"
        else:
            variant = get_variant(m.policy.variant).name
            pop = m.population or Population.midpoint()
            try:
                run_cfg = getattr(m.policy, "sim_config", None)  # a trained run's whole simulation
                base = run_cfg if isinstance(run_cfg, SimConfig) else SimConfig()
                if initial_belief is not None:
                    base = dataclasses.replace(base, initial_belief=initial_belief)
                cfg = sim_config_for(data, float(m.policy.dt), max(g.n_steps for g in segs), base,
                                     policy=m.policy)
                r = rollout(m.policy, variant, pop, segs, repeats, seed, config=cfg,
                            deterministic=deterministic)
            except ValueError as e:
                raise EvaluationError(f"model {m.name}: {e}") from e
        s = score(r, ref, real_features, real_classes)
        feats_by_model[m.name] = s.pop("_features")
        s["variant"] = variant
        s["population"] = m.population.to_flat() if m.population is not None else None
        s["population_source"] = m.population_source
        s["warnings"] = m.warnings
        if m.policy is not None:
            beliefs[m.name] = cfg.initial_belief
        models[m.name] = s
        rolls[m.name] = r
    meta = {"data": data_path, "n_pairs": len(segs), "repeats": repeats, "seed": seed,
            "deterministic": deterministic, "features": list(FEATURES), "initial_belief": beliefs}
    doc = {"models": models, "real_outcomes": real_outcomes, "meta": meta}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "table.json", json.dumps(doc, indent=2, sort_keys=False, default=float) + "\n")
    atomic_write_text(out / "table.md", table_markdown(models, real_outcomes, meta))
    if make_figures:
        write_figures(out, models, rolls, feats_by_model, real_states, real_features, real_classes)
    return doc


def write_figures(out: Path, models: dict, rolls: dict[str, Rollouts],
                  feats: dict[str, dict[str, np.ndarray]], real_states: Any,
                  real_features: dict[str, np.ndarray], real_classes: list[str]) -> None:
    """All figures of the report into ``out`` (see the module doc)."""
    sim_names = list(rolls)
    scores = {n: models[n]["features"] for n in sim_names}
    figures.distributions(real_features, feats, scores, KEY_FEATURES, out / "distributions.png")
    figures.distributions(real_features, feats, scores, FEATURES, out / "distributions_all.png")
    states = {n: rolls[n].states for n in sim_names}
    segment = {n: rolls[n].segment for n in sim_names}
    rows, labels = representative_rows(real_classes)
    pair_ids = [rolls[sim_names[0]].segments[i].pair_id for i in rows]
    figures.trajectories(real_states, states, segment, rows,
                         [f"{pid}\n{lab}" for pid, lab in zip(pair_ids, labels, strict=True)],
                         out / "trajectories.png")
    all_rows = list(range(real_states.shape[0]))
    all_labels = [f"{rolls[sim_names[0]].segments[i].pair_id}\n{real_classes[i]}" for i in all_rows]
    for n in sim_names:
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in n)
        figures.trajectories(real_states, {n: states[n]}, {n: segment[n]}, all_rows, all_labels,
                             out / f"trajectories_{safe}.png")
    figures.speed_profiles(real_states, states, segment, out / "speed_profiles.png")
    gaze = {}
    target = {}
    for n in sim_names:
        r = rolls[n]
        if r.variant in VARIANTS and VARIANTS[r.variant].acuity:
            world = np.degrees(np.where(r.ped_live, r.states.ped_heading + r.gaze, np.nan))
            gaze[n] = world
        if r.variant in VARIANTS and VARIANTS[r.variant].veh_lowpass:
            target[n] = np.where(r.veh_live, r.veh_target, np.nan)
    if gaze:
        figures.histogram_panels(gaze, "gaze direction from +y (deg, > 0 towards the vehicle)",
                                 np.linspace(-120, 120, 49), out / "gaze.png")
    if target:
        figures.histogram_panels(target, "driver target acceleration (m/s²)",
                                 np.linspace(-5, 3, 33), out / "target_accel.png")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fitting.evaluate", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="canonical CSV (with its .meta.json beside it)")
    ap.add_argument("--model", action="append", default=[], metavar="NAME=SPEC",
                    help="replay | BC folder | SAC run folder | constant:VARIANT | random:VARIANT")
    ap.add_argument("--fit", action="append", default=[], metavar="NAME=result.json",
                    help="score model NAME at the population of this fit result")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--repeats", type=int, default=5, help="rollouts per pair (paper: 5)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the rollouts' episode seeds")
    ap.add_argument("--deterministic", action="store_true", help="deterministic policy actions")
    ap.add_argument("--no-figures", action="store_true", help="tables only")
    ap.add_argument("--initial-belief", default=None, choices=INITIAL_BELIEFS,
                    help="the pedestrian's belief at a rollout's start: a look at the vehicle, or the "
                         "paper's literal gaze 0 (docs/environment.md \"Initial belief\"); default: "
                         "each run's own, the one it was trained with")
    a = ap.parse_args(argv)
    try:
        if not a.model:
            raise EvaluationError("give at least one --model NAME=SPEC")
        if a.repeats < 1:
            raise EvaluationError(f"--repeats must be >= 1, got {a.repeats}")
        refuse_run_folder(a.out, "--out")
        check_out_folder(a.out, "--out")  # before any rollout: new or empty, writable
        data = load_set(a.data)
        fits = dict(_parse_pairs(a.fit, "fit"))
        model_pairs = _parse_pairs(a.model, "model")
        names = [n for n, _ in model_pairs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise EvaluationError(f"--model: duplicate name(s) {sorted(dup)}")
        unknown = set(fits) - set(names)
        if unknown:
            raise EvaluationError(f"--fit for unknown model(s) {sorted(unknown)}; models: {names}")
        specs = []
        for name, spec in model_pairs:
            policy = load_policy(name, spec, data)
            if policy is None:
                pop, src = None, "n/a (replay of the real data)"
                if name in fits:
                    raise EvaluationError(f"--fit {name}: a replay has no population")
            elif name in fits:
                pop, src = load_population(fits[name]), f"fitted: {fits[name]}"
            elif not get_variant(policy.variant).params:
                pop, src = Population.midpoint(), (f"n/a ({get_variant(policy.variant).name} uses no "
                                                   "non-policy parameter)")
            else:
                pop, src = Population.midpoint(), "midpoint of the paper's ranges (not fitted)"
            warn = []
            site = getattr(policy, "geometry", None)
            if site is not None and site != data.site:
                warn.append(f"model {name} was trained at site {site.to_dict()}, evaluated at the data's "
                            f"site {data.site.to_dict()}")
                print(f"warning: {warn[-1]}", file=sys.stderr)
            ext_warn = policy_extent_warning(policy, data, f"model {name}")  # printed at load
            if ext_warn:
                warn.append(ext_warn)
            specs.append(ModelSpec(name, spec, policy, pop, src, warn))
        evaluate(data, specs, Path(a.out), a.repeats, a.seed, a.deterministic, not a.no_figures, a.data,
                 a.initial_belief)
    except (EvaluationError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(Path(a.out, "table.md").read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
