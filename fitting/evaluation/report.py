"""The paper's evaluation report: roll out every model, score it against the real data,
write table.json, table.md and the figures (the library of ``python -m fitting.evaluate``)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from data.derived.pair_sim import sim_config_for
from data.derived.splits import Segment
from fitting.evaluation import figures
from fitting.evaluation.models import EvaluationError, ModelSpec
from fitting.evaluation.rollout import full_segments, replay, rollout
from fitting.evaluation.rollout_record import Rollouts
from fitting.measures.features import FEATURES, KEY_FEATURES, compute_features, states_from_pairs
from fitting.measures.metrics import (
    RealReference,
    composite,
    displacement_errors,
    feature_nll,
    ks_statistics,
    reverse_nll,
)
from fitting.measures.outcomes import OUTCOMES, classify_outcomes, outcome_shares
from pedmujoco.humans.params import Population
from pedmujoco.sim.config import SimConfig
from pedmujoco.task.variants import VARIANTS, get_variant
from pedmujoco.tools.atomic import atomic_write_text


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
                    "rollouts": r.n,
                    **({} if r.context_collided is None  # runs with context: hits of replayed road users
                       else {"context_collision_share": float(np.mean(r.context_collided))})},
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
    if any("context_collision_share" in models[n]["details"] for n in names):
        lines.append("| context collision | 0.00 | " + " | ".join(
            _fmt(models[n]["details"].get("context_collision_share", float("nan"))) for n in names) + " |")
    lines += ["", "Rule (fitting/measures/outcomes.py `classify_outcomes`): "
              "who first passes the conflict point "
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
                r = rollout(m.policy, variant, pop, segs, repeats, seed, config=cfg, data=data,
                            deterministic=deterministic)  # data: each pair's own context (runs with it)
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
