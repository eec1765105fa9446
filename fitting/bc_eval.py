"""Errors of a behavioural-cloning policy on a data set: one step (open loop) and closed loop.

Why in fitting: the closed-loop numbers must be the evaluator's own (``fitting.evaluation.rollout``
and ``fitting.measures.metrics``), so that they match ``fitting.evaluate``; training only fits
the nets. The replay of the inverted data actions is reported beside every error as
its floor.

``python -m fitting.bc_eval --data PATH --bc DIR`` writes ``DIR/report.json`` (all pairs,
and the held-out pairs when the BC run held a fold out) and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from data.canonical.load import InteractionSet, load_set
from fitting.evaluation.rollout import full_segments, rollout
from fitting.measures.metrics import displacement_errors
from pedmujoco.humans.params import Population
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.tools.atomic import atomic_write_json
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState
from training.bc.folder import BC_JSON, load_bc
from training.bc.model import BCPolicy
from training.bc.pipeline import bc_sim_config
from training.bc.samples import (
    NC,
    PED_ACTIONS,
    VEH_ACTIONS,
    BCSamples,
    action_bounds,
    build_samples,
    invert_actions,
    pair_features,
)
from training.runfolder.run_dir import refuse_run_folder

REPORT = "report.json"


def _new_sim(n: int, starts: Sequence[StartState], cfg: SimConfig) -> BatchSim:
    """BatchSim with NC, episode i started at ``starts[i]``. NC draws nothing that
    matters (no noise, no parameters), so a fixed generator and the midpoint population do."""
    sim = BatchSim(n, NC, cfg)
    rng = np.random.default_rng(0)
    sampler = EmbeddedStartSampler(cfg.geometry)
    pop = Population.midpoint()
    for i, st in enumerate(starts):
        sim.reset_one(i, draw_episode(rng, sampler, cfg.max_steps, population=pop, start=st))
    return sim


class ReplayPolicy:
    """NC joint policy that plays back fixed per-pair action sequences, one step per
    ``act`` call (rows = pairs, as ``fitting.evaluation.rollout`` orders them with repeats=1); after
    a sequence ends its last action is held."""

    def __init__(self, ped: Sequence[np.ndarray], veh: Sequence[np.ndarray], dt: float) -> None:
        self.variant, self.dt, self.k = NC, float(dt), 0
        self._ped, self._veh = list(ped), list(veh)

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray,
            deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        k = self.k
        self.k += 1
        return (np.array([a[min(k, len(a) - 1)] for a in self._ped]),
                np.array([a[min(k, len(a) - 1)] for a in self._veh]))


def closed_loop(s: InteractionSet, policy: Any, pairs: Sequence[int] | None = None,
                cfg: SimConfig | None = None) -> dict[str, float]:
    """Closed-loop ADE/FDE (m) of ``policy`` rolled out from each pair's observed start
    for the pair's whole length, with the evaluator's own code (``fitting.evaluation.rollout.rollout``,
    one deterministic rollout per pair, finished agents continued at constant velocity;
    ``fitting.measures.metrics.displacement_errors``), so the numbers match ``fitting.evaluate``."""
    idx = list(range(len(s.pairs))) if pairs is None else list(pairs)
    segs = full_segments([s.pairs[i] for i in idx])
    r = rollout(policy, "NC", Population.midpoint(), segs, repeats=1, seed=0,
                config=cfg or bc_sim_config(s), deterministic=True)
    d = displacement_errors(r.states, r.real_states(), r.segment)
    return {"ped_ade_m": d.ade_ped, "ped_fde_m": d.fde_ped, "veh_ade_m": d.ade_veh,
            "veh_fde_m": d.fde_veh, "collisions": int(r.collided.sum())}


def one_step(s: InteractionSet, samples: BCSamples, ped_a: np.ndarray, veh_a: np.ndarray,
             cfg: SimConfig | None = None) -> dict[str, float]:
    """Open-loop position error: from every true state k, one NC simulator step with the
    given actions, compared with the observed state k+1 (metres)."""
    cfg = cfg or bc_sim_config(s)
    starts, nxt = [], []
    for i, k in zip(samples.pair_index, samples.step, strict=True):
        p = s.pairs[int(i)]
        st = p.start_state(int(k))
        fv = pair_features(p)[1]
        starts.append(st._replace(veh_accel=float(fv["veh_accel"][k])))
        nxt.append((p.ped_x[k + 1], p.ped_y[k + 1], p.veh_x[k + 1]))
    sim = _new_sim(len(starts), starts, cfg)
    sim.step(ped_a, veh_a)
    nx = np.asarray(nxt)
    return {"ped_pos_err_m": float(np.mean(np.hypot(sim.ped.x - nx[:, 0], sim.ped.y - nx[:, 1]))),
            "veh_pos_err_m": float(np.mean(np.abs(sim.veh.x - nx[:, 2])))}


def action_errors(samples: BCSamples, ped_a: np.ndarray, veh_a: np.ndarray) -> dict[str, float]:
    """One-step action MSE per output (physical units^2) and the targets' variance, so
    that 'close to zero' has a scale: R^2 = 1 - mse / var."""
    out: dict[str, float] = {}
    for names, pred, true in ((PED_ACTIONS, ped_a, samples.ped_y), (VEH_ACTIONS, veh_a, samples.veh_y)):
        for j, n in enumerate(names):
            mse = float(np.mean((pred[:, j] - true[:, j]) ** 2))
            var = float(np.var(true[:, j]))
            out[f"{n}_mse"] = mse
            out[f"{n}_var"] = var
            out[f"{n}_r2"] = 1.0 - mse / var if var > 0 else float("nan")
    return out


def evaluate(s: InteractionSet, policy: BCPolicy, pairs: Sequence[int] | None = None) -> dict[str, Any]:
    """One-step (open-loop) and closed-loop errors of ``policy`` on the selected pairs,
    with the replay of the inverted data actions as the floor of both."""
    cfg = bc_sim_config(s)
    idx = list(range(len(s.pairs))) if pairs is None else list(pairs)
    smp = build_samples(s, idx, cfg)
    pa, va = policy.act_raw(smp.ped_x, smp.veh_x)
    rep_p, rep_v = smp.ped_y, smp.veh_y
    res: dict[str, Any] = {
        "pairs": [s.pairs[i].pair_id for i in idx],
        "rows": int(len(smp.ped_x)),
        "one_step_actions": action_errors(smp, pa, va),
        "one_step_position": one_step(s, smp, pa, va, cfg),
        "one_step_position_replay": one_step(s, smp, rep_p, rep_v, cfg),
        "actions_clipped_fraction": smp.clipped_fraction,
    }

    inv = [invert_actions(s.pairs[i]) for i in idx]
    lo_p, hi_p, lo_v, hi_v = action_bounds(cfg)
    replay = ReplayPolicy([np.clip(p, lo_p, hi_p) for p, _ in inv],
                          [np.clip(v, lo_v, hi_v) for _, v in inv], policy.dt)
    res["closed_loop"] = closed_loop(s, policy, idx, cfg)
    res["closed_loop_replay"] = closed_loop(s, replay, idx, cfg)
    return res


def _summary(report: dict[str, Any]) -> str:
    lines = []
    for key in ("all_pairs", "held_out_pairs"):
        if key not in report:
            continue
        r = report[key]
        a, o, orep = r["one_step_actions"], r["one_step_position"], r["one_step_position_replay"]
        c, crep = r["closed_loop"], r["closed_loop_replay"]
        lines.append(f"[{key}: {len(r['pairs'])} pairs, {r['rows']} rows]")
        lines.append("  one-step actions: " + ", ".join(
            f"{n} MSE {a[n + '_mse']:.4g} (R^2 {a[n + '_r2']:.3f})" for n in (*PED_ACTIONS, *VEH_ACTIONS)))
        lines.append(f"  one-step position error: ped {o['ped_pos_err_m']:.3f} m, veh "
                     f"{o['veh_pos_err_m']:.3f} m (replay of data actions: ped "
                     f"{orep['ped_pos_err_m']:.3f} m, veh {orep['veh_pos_err_m']:.3f} m)")
        lines.append(f"  closed loop: ped ADE {c['ped_ade_m']:.3f} m FDE {c['ped_fde_m']:.3f} m, veh ADE "
                     f"{c['veh_ade_m']:.3f} m FDE {c['veh_fde_m']:.3f} m")
        lines.append(f"  closed-loop replay of data actions: ped ADE {crep['ped_ade_m']:.3f} m FDE "
                     f"{crep['ped_fde_m']:.3f} m, veh ADE {crep['veh_ade_m']:.3f} m FDE "
                     f"{crep['veh_fde_m']:.3f} m")
    return "\n".join(lines)


def report(s: InteractionSet, bc_dir: str | Path) -> dict[str, Any]:
    """Errors on all pairs, and on the held-out pairs of the BC run's split if it has one."""
    bc_dir = Path(bc_dir)
    policy = load_bc(bc_dir)
    meta = json.loads((bc_dir / BC_JSON).read_text(encoding="utf-8"))
    out: dict[str, Any] = {"training": meta.get("training", {}), "all_pairs": evaluate(s, policy)}
    held = (meta.get("split") or {}).get("held_out") or []
    if held:
        ids = {p.pair_id: i for i, p in enumerate(s.pairs)}
        missing = [h for h in held if h not in ids]
        if missing:
            raise ValueError(f"{bc_dir / BC_JSON}: held-out pairs {missing[:3]} are not in the data set")
        out["held_out_pairs"] = evaluate(s, policy, [ids[p] for p in held])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fitting.bc_eval", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="canonical data set the BC policy was trained on")
    ap.add_argument("--bc", required=True, help="BC output folder (python -m training.bc)")
    a = ap.parse_args(argv)
    try:
        refuse_run_folder(a.bc, "--bc")  # the report goes into --bc: never into a SAC run
        rep = report(load_set(a.data), a.bc)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    atomic_write_json(Path(a.bc) / REPORT, rep)
    print(_summary(rep))
    print(f"wrote {Path(a.bc) / REPORT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
