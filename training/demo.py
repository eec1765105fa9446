"""``make demo`` part 2: a short VMC training run, its success rate on fresh start states, a video.

Four minutes of wall-clock stop short of a trained model (VMC reaches 95 % success in
about 5-6 min on 2 idle cores, docs/training.md, and later on a loaded or slower machine);
the point is to show the whole path: training writes a run
folder, ``training.loader.load_run`` loads it, and the batched evaluator scores it on
start states that neither training nor its periodic evaluations used. It ends by
rendering one episode of the trained pair (top and pedestrian-gaze views) to
``demo/episode.mp4`` so there is something to watch.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from pedmujoco.envs.episode import run_episode
from pedmujoco.sim.batch import BatchSim, draw_episode
from pedmujoco.views.gl import GLUnavailable
from pedmujoco.views.render import render_episode
from training.loader import load_run
from training.runfolder.site import training_site
from training.sac.evaluation import evaluate_policy_batch
from training.sac.launch import start_run
from training.settings.config import TrainConfig


def score_on_fresh_states(run_dir: Path, episodes: int, seed: int) -> dict[str, float]:
    """Success of the run's deterministic policies on ``episodes`` new start states."""
    pol = load_run(run_dir)
    cfg = TrainConfig.from_dict(pol.config["settings"])
    site = training_site(cfg)
    rng = np.random.default_rng([seed, 99])  # a stream the trainer never draws from
    draws = [draw_episode(np.random.default_rng(int(rng.integers(2**63))), site.sampler,
                          site.sim_cfg.max_steps) for _ in range(episodes)]
    sim = BatchSim(episodes, pol.variant, pol.sim_config)

    def act(agent: str, obs: np.ndarray) -> np.ndarray:
        return pol._act(agent, obs, deterministic=True)

    return evaluate_policy_batch(sim, draws, act)


DEMO_VIDEO = Path("demo") / "episode.mp4"
DEMO_VIEWS = ("top", "pedestrian")  # the site from above and what the pedestrian's gaze sees


def render_demo_episode(run_dir: Path, out: Path, seed: int) -> str:
    """One episode of the run's deterministic pair rendered to ``out``; returns its outcome."""
    pol = load_run(run_dir)
    trace = run_episode(pol, seed=seed, config=pol.sim_config)
    render_episode(trace, DEMO_VIEWS, out=out)
    return ", ".join(k for k, v in trace.outcome.items() if v) or "no outcome"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=4.0, help="training wall-clock budget")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=300, help="fresh evaluation episodes")
    p.add_argument("--out", default=None)
    p.add_argument("--video", type=Path, default=DEMO_VIDEO, help="mp4 of one episode of the trained pair")
    a = p.parse_args(argv)
    out = Path(a.out) if a.out else Path("runs") / f"demo-VMC-{a.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    cfg = TrainConfig(variant="VMC", seed=a.seed, steps=10**8, max_minutes=a.minutes)
    print(f"training VMC (pedestrian and driver SAC together) for {a.minutes:g} min -> {out}", flush=True)
    tr = start_run(cfg, out, progress=sys.stderr.isatty())
    reason = tr.run()
    print(f"stopped ({reason}) after {tr.env_steps:,} joint steps, {tr.episodes:,} episodes, "
          f"{tr.grad_steps():,} gradient steps per agent")
    r = score_on_fresh_states(out, a.episodes, a.seed)
    print(f"on {a.episodes} fresh start states (deterministic policies): success "
          f"{r['success_rate']:.1%} (both at goal, no collision), collisions {r['collision_rate']:.1%}, "
          f"pedestrian at goal {r['ped_goal_rate']:.1%}, vehicle at goal {r['veh_goal_rate']:.1%}, "
          f"pedestrian crossed first {r['ped_first']:.1%}")
    print(f"reward curve: {out / 'reward_curve.png'}; continue training with: "
          f"python -m training.sac --resume {out} --steps N")
    try:
        outcome = render_demo_episode(out, a.video, a.seed)
    except GLUnavailable as e:
        print(f"no video: {e}", file=sys.stderr)
        return 0
    print(f"one episode of the trained pair ({outcome}), top and pedestrian-gaze views: {a.video}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
