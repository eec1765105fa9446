"""Training speed of ``training.sac.run`` on this machine (a benchmark, not a test).

The measurements:

``throughput``  joint environment steps/s with no learning (uniform warm-up actions:
                simulation + replay-buffer writes only), gradient steps/s per model,
                and the joint rate with the default training schedule.
``quality``     time to quality: train VMC with the default settings and evaluate every
                ``eval_every`` steps on fixed fresh start states (deterministic actions);
                report the wall-clock until at least 95% of the evaluation episodes end
                with both agents at their goals and no collision. Prints the success
                curve and the per-phase profile (what limits the speed).
``compare``     ``quality`` twice in one run, one after the other on the same machine: the
                defaults before issue 16 (``training.settings.config.BEFORE_ISSUE_16``: one process,
                shared random streams, SB3's default Adam, 4 gradient steps of 256 per
                training call) and today's; prints both times and their ratio.

    python bench/train_speed.py throughput
    python bench/train_speed.py quality --out runs/bench-ttq [--minutes 40] [--seed 0] [--batch-size 512 ...]
    python bench/train_speed.py compare --out runs/bench-cmp [--minutes 40] [--seed 0]
    python bench/train_speed.py processes [--repeats 3] [--batch-size 512 ...]

``processes``   the same short run (45k steps, 40k of them learning, no evaluation) with
                one and with two learner processes, ``--repeats`` times each, alternating:
                wall and CPU of each, to see what the second process gives on this machine.
``hr``          the human regulariser's cost (issue 32: at most 1.3x): the same short run
                (VMC, 20k steps, learning from 1k, no evaluation) without and with
                ``--hr-lambda`` (default 1) and ``--hr-bc`` (default models/dut/BC),
                ``--repeats`` times each, alternating; prints the CPU seconds per env step
                of both (both learner processes counted) and their ratio.

    python bench/train_speed.py hr [--repeats 3] [--hr-lambda 1] [--hr-bc models/dut/BC]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pedmujoco.tools.settings_cli import add_fields
from training.sac.launch import resume_run, start_run
from training.sac.trainer import Trainer
from training.settings.config import BEFORE_ISSUE_16, TrainConfig, explicit_overrides


def profile_table(tr: Trainer) -> str:
    t = tr.timers.t
    total = sum(t.values()) or 1.0
    lines = [f"{'phase':<15}{'s':>9}{'share':>8}"]
    for k, v in sorted(t.items(), key=lambda kv: -kv[1]):
        lines.append(f"{k:<15}{v:>9.1f}{v / total:>8.1%}")
    return "\n".join(lines)


def loop_seconds(tr: Trainer) -> float:
    """Wall-clock of the loop without checkpoint writing (a once-per-100k-steps cost)."""
    return sum(v for k, v in tr.timers.t.items() if k != "checkpoint")


def throughput(seed: int) -> None:
    base = TrainConfig(seed=seed)
    with tempfile.TemporaryDirectory() as d:
        # 1. Simulation and buffer writes only.
        cfg = dataclasses.replace(base, steps=20_000, learning_starts=10**9, eval_every=10**9,
                                  checkpoint_every=10**9, buffer_size=50_000)
        tr = start_run(cfg, Path(d) / "collect")
        c0 = time.process_time()
        tr.run()
        dt = loop_seconds(tr)
        print(f"collection only (n_envs={cfg.n_envs}): {tr.env_steps / dt:,.0f} env steps/s "
              f"(CPU {time.process_time() - c0:.1f} s incl. final checkpoint)")
        print(profile_table(tr))
        # 2. Gradient steps at the default net and batch.
        m = tr.models["pedestrian"]
        m.train(gradient_steps=20, batch_size=cfg.batch_size)  # warm-up (torch lazy init)
        n = 400
        t0, c0 = time.perf_counter(), time.process_time()
        m.train(gradient_steps=n, batch_size=cfg.batch_size)
        gs = n / (time.perf_counter() - t0)
        print(f"(CPU {1e3 * (time.process_time() - c0) / n:.1f} ms per gradient step)")
        print(f"gradient steps (net {list(cfg.net_arch)}, batch {cfg.batch_size}, "
              f"{cfg.torch_threads} torch thread(s)): {gs:,.0f} /s per model ({1e3 / gs:.1f} ms each)")
        # 3. The default schedule, learning.
        cfg2 = dataclasses.replace(base, steps=15_000, learning_starts=5_000, eval_every=10**9,
                                   checkpoint_every=10**9, buffer_size=50_000)
        tr2 = start_run(cfg2, Path(d) / "learn")
        tr2.run()
        dt = loop_seconds(tr2)
        print(f"default schedule (incl. warm-up): {tr2.env_steps / dt:,.0f} env steps/s, "
              f"{2 * tr2.grad_steps() / dt:,.0f} gradient steps/s (both models)")
        print(profile_table(tr2))


def quality(out: Path, minutes: float, seed: int, threshold: float,
            settings: dict[str, Any] | None = None) -> float | None:
    """Train to ``threshold`` success (or ``minutes`` of wall-clock); returns the wall-clock
    minutes to it, None if not reached. ``settings``: TrainConfig fields over the defaults."""
    if (out / "checkpoint").exists():
        tr = resume_run(out, {"stop_success": threshold, "max_minutes": minutes}, progress=False)
    else:
        cfg = TrainConfig(variant="VMC", seed=seed, steps=10**8, stop_success=threshold,
                          max_minutes=minutes, **(settings or {}))
        tr = start_run(cfg, out, progress=False)
    print(f"run folder {out}; settings: {tr.cfg}", flush=True)
    reason = tr.run()
    print(f"stopped: {reason}")
    print(f"{'env_steps':>10}{'wall_min':>10}{'cpu_min':>9}{'grad_steps':>11}{'success':>9}{'collision':>10}"
          f"{'ped_goal':>9}{'veh_goal':>9}{'ped_first':>10}")
    hit = None
    for r in tr.eval_rows:
        print(f"{r['env_steps']:>10}{r['wall_s'] / 60:>10.1f}{r['cpu_s'] / 60:>9.1f}{r['grad_steps']:>11}"
              f"{r['success_rate']:>9.3f}"
              f"{r['collision_rate']:>10.3f}{r['ped_goal_rate']:>9.3f}{r['veh_goal_rate']:>9.3f}"
              f"{r['ped_first']:>10.3f}")
        if hit is None and r["success_rate"] >= threshold:
            hit = r
    if hit:
        print(f"time to quality ({threshold:.0%} success): {hit['wall_s'] / 60:.1f} min wall-clock "
              f"({hit['cpu_s'] / 60:.1f} CPU min, a learner process of its own included), "
              f"{hit['env_steps']} env steps, {hit['grad_steps']} gradient steps per model")
    else:
        best = max(tr.eval_rows, key=lambda r: r["success_rate"]) if tr.eval_rows else None
        print(f"{threshold:.0%} success not reached in {tr.cpu_s / 60:.1f} CPU min "
              f"({tr.wall_s / 60:.1f} min wall-clock)"
              + (f"; best {best['success_rate']:.3f} at {best['cpu_s'] / 60:.1f} CPU min" if best else ""))
    print(f"{tr.env_steps / max(tr.wall_s, 1e-9):,.0f} env steps/s overall, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end")
    print(profile_table(tr))
    RATES[str(out)] = tr.env_steps / max(tr.wall_s, 1e-9)
    return hit["wall_s"] / 60 if hit else None


RATES: dict[str, float] = {}  # run folder -> joint env steps per wall-clock second over the run


def compare(out: Path, minutes: float, seed: int, threshold: float) -> None:
    """The defaults before issue 16 and today's, one after the other, on the same machine."""
    times = {}
    for name, folder, settings in (("before issue 16", "before", dict(BEFORE_ISSUE_16)),
                                   ("today's defaults", "today", {})):
        print(f"\n=== {name}: {settings or 'TrainConfig()'} ===", flush=True)
        times[name] = quality(out / folder, minutes, seed, threshold, settings)
    print(f"\nload average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end")
    for name, t in times.items():
        print(f"{name:<18} time to {threshold:.0%}: " + (f"{t:.1f} min" if t else f"not in {minutes} min"))
    old, new = times["before issue 16"], times["today's defaults"]
    if old and new:
        print(f"speed-up in time to {threshold:.0%}: {old / new:.2f}x")
    r_old, r_new = RATES[str(out / "before")], RATES[str(out / "today")]
    print(f"speed-up at equal work: {r_new:,.0f} against {r_old:,.0f} env steps/s over each run "
          f"({r_new / r_old:.2f}x; the two runs draw different random numbers, so their learning "
          "curves differ)")


#: TrainConfig fields the bench fixes itself (the rest may be given as in training.sac.run).
FIXED = ("variant", "seed", "steps", "stop_success", "max_minutes", "tensorboard", "rerun_every")


def processes(seed: int, repeats: int, settings: dict[str, Any]) -> None:
    """One and two learner processes on the same work, alternating (docs/training.md)."""
    walls: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as d:
        for r in range(repeats):
            for lp in (1, 2):
                cfg = TrainConfig(**{**settings, "variant": "VMC", "seed": seed, "steps": 45_000,
                                     "learning_starts": 5_000, "eval_every": 10**9,
                                     "checkpoint_every": 10**9, "checkpoint_minutes": 0.0,
                                     "tensorboard": False, "learner_processes": lp})
                tr = start_run(cfg, Path(d) / f"r{r}-{lp}", progress=False)
                tr.run()
                walls[lp].append(tr.wall_s)
                t = tr.timers.t
                print(f"learner processes {lp}: wall {tr.wall_s:.1f} s, CPU {tr.cpu_s:.1f} s (both "
                      f"processes), actor calls {t.get('act', 0.0):.1f} s, simulation "
                      f"{t.get('simulate', 0.0):.1f} s", flush=True)
    for lp, w in walls.items():
        print(f"{lp} process(es): wall {min(w):.1f}-{max(w):.1f} s over {len(w)} runs")


HR_BC = Path(__file__).resolve().parents[1] / "models" / "dut" / "BC"
"""The BC folder ``hr`` regularises with unless ``--hr-bc`` names another (a published one)."""
HR_STEPS, HR_LEARNING_STARTS = 20_000, 1_000
"""``hr``'s run: nearly all of it learning, so the ratio is that of training, not of warm-up."""


def human_regulariser(seed: int, repeats: int, settings: dict[str, Any]) -> float:
    """CPU per env step without and with the regulariser, alternating (docs/training.md
    "Human regulariser"); returns the ratio of the medians, with / without."""
    hr = {"hr_lambda": settings.pop("hr_lambda", 1.0), "hr_bc": settings.pop("hr_bc", str(HR_BC)),
          **({"hr_bc_sd": settings.pop("hr_bc_sd")} if "hr_bc_sd" in settings else {})}
    per_step: dict[str, list[float]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as d:
        for r in range(repeats):
            for name, extra in (("without", {}), ("with", hr)):
                cfg = TrainConfig(**{**settings, **extra, "variant": "VMC", "seed": seed, "steps": HR_STEPS,
                                     "learning_starts": HR_LEARNING_STARTS, "eval_every": 10**9,
                                     "checkpoint_every": 10**9, "checkpoint_minutes": 0.0,
                                     "tensorboard": False})
                tr = start_run(cfg, Path(d) / f"r{r}-{name}", progress=False)
                tr.run()
                per_step[name].append(tr.cpu_s / tr.env_steps)
                print(f"{name:<8} the regulariser: {tr.cpu_s:6.1f} CPU s over {tr.env_steps} env steps = "
                      f"{1e3 * tr.cpu_s / tr.env_steps:.3f} ms per env step (wall {tr.wall_s:.1f} s, "
                      f"gradient {tr.timers.t.get('gradient', 0.0):.1f} s)", flush=True)
    without, with_hr = statistics.median(per_step["without"]), statistics.median(per_step["with"])
    ratio = with_hr / without
    print(f"CPU seconds per env step (median of {repeats}): without {without:.6f}, with "
          f"{with_hr:.6f} (hr_lambda {hr['hr_lambda']}, BC {hr['hr_bc']}); ratio {ratio:.3f} "
          f"(issue 32: at most 1.3); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return ratio


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("what", choices=("throughput", "quality", "compare", "processes", "hr"))
    p.add_argument("--out", default="runs/bench-ttq")
    p.add_argument("--minutes", type=float, default=40.0,
                   help="budget of each run, wall-clock minutes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threshold", type=float, default=0.95)
    p.add_argument("--repeats", type=int, default=3, help="processes, hr: runs of each kind")
    add_fields(p.add_argument_group("quality, processes, hr: training settings over the defaults "
                                    "(as training.sac.run)"), TrainConfig, given_only=True, skip=FIXED)
    a = p.parse_args(argv)
    given = {k: v for k, v in explicit_overrides(a).items() if k not in FIXED}  # --seed is the bench's
    if a.what == "throughput":
        throughput(a.seed)
    elif a.what == "processes":
        processes(a.seed, a.repeats, given)
    elif a.what == "hr":
        human_regulariser(a.seed, a.repeats, given)
    elif a.what == "compare":
        compare(Path(a.out), a.minutes, a.seed, a.threshold)
    else:
        quality(Path(a.out), a.minutes, a.seed, a.threshold, given)
    return 0


if __name__ == "__main__":
    sys.exit(main())
