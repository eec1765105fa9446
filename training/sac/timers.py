"""The trainer's wall-clock profile: seconds per phase of the loop, summed over the run.

Why a module of its own: every part of the loop adds to it (collection, gradient steps,
evaluation, reruns, checkpoints), the checkpoint keeps it and bench/train_speed.py
reports it, so it belongs to none of those parts.
"""

from __future__ import annotations


class Timers:
    """Wall-clock per phase of the loop (the profile the benchmark reports), seconds."""

    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, name: str, dt: float) -> None:
        self.t[name] = self.t.get(name, 0.0) + dt

