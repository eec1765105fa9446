"""Costs of the ecosystem layers (issue 17): render(), the single-agent wrapper, an exported actor.

    python bench/ecosystem_speed.py [--steps 5000] [--frames 50]

Prints, for VMC:
- joint steps/s of ``CrossingEnv`` with ``render_mode=None`` and with
  ``render_mode="rgb_array"`` but no ``render()`` call (the mode alone must cost nothing);
- ms per ``render()`` frame for the top view and for all three views (320x240 each);
- single-agent steps/s of ``pedmujoco/Pedestrian-VMC-v0`` against the scripted IDM driver.
Best of 3 runs each (a shared 2-core machine: the slower runs measure the neighbours).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pedmujoco.envs.env import CrossingEnv
from pedmujoco.envs.wrappers import single_agent


def _joint_rate(render_mode: str | None, n: int) -> float:
    env = CrossingEnv("VMC", render_mode=render_mode)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    t0 = time.perf_counter()
    for _ in range(n):
        env.step({a: env.action_space(a).low + rng.random(env.action_space(a).shape)
                  * (env.action_space(a).high - env.action_space(a).low) for a in env.agents})
        if not env.agents:
            env.reset()
    return n / (time.perf_counter() - t0)


def _frame_ms(views: str, n: int) -> float:
    env = CrossingEnv("VMC", render_mode="rgb_array", render_view=views)
    env.reset(seed=0)
    env.render()  # GL context and scene built here, not timed
    t0 = time.perf_counter()
    for _ in range(n):
        env.render()
    env.close()
    return 1e3 * (time.perf_counter() - t0) / n


def _single_rate(n: int) -> float:
    env = single_agent("VMC", "pedestrian", "idm")
    env.reset(seed=0)
    a = np.array([1.3, 0.0, 0.0])
    t0 = time.perf_counter()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=50)
    a = ap.parse_args()
    best = lambda f, *args: max(f(*args) for _ in range(3))  # noqa: E731
    print(f"CrossingEnv VMC, render_mode=None:          {best(_joint_rate, None, a.steps):8.0f} steps/s")
    print(f"CrossingEnv VMC, render_mode='rgb_array':   {best(_joint_rate, 'rgb_array', a.steps):8.0f} "
          "steps/s (no render() calls)")
    top_ms = min(_frame_ms("top", a.frames) for _ in range(3))
    print(f"render() top view 320x240:                  {top_ms:8.1f} ms")
    print(f"render() top,pedestrian,driver 3x320x240:   "
          f"{min(_frame_ms('top,pedestrian,driver', a.frames) for _ in range(3)):8.1f} ms")
    print(f"Pedestrian-VMC-v0 vs IDM driver:            {best(_single_rate, a.steps):8.0f} steps/s")


if __name__ == "__main__":
    main()
