"""What the training loop does every N steps, and when it stops: small callback-like objects.

In the spirit of SB3's ``EveryNTimesteps``, ``CheckpointCallback`` and ``EvalCallback``:
each schedule is called after every batched step with the step count and returns a
stop reason or None. The loop runs them in order and stops at the first reason, so the
order is part of the behaviour (log, rerun, evaluate, time limits, checkpoint).
"""

from __future__ import annotations

import time
from collections.abc import Callable


class EveryNSteps:
    """Calls ``on_fire`` each time the step count reaches ``next_at``, then moves it on by
    ``interval`` (0 = never). ``on_fire`` may return a stop reason."""

    def __init__(self, name: str, interval: int, on_fire: Callable[[], str | None]) -> None:
        self.name = name
        self.interval = int(interval)
        self.next_at = self.interval
        self.on_fire = on_fire

    def __call__(self, env_steps: int) -> str | None:
        if self.interval <= 0 or env_steps < self.next_at:
            return None
        self.next_at += self.interval
        return self.on_fire()


class StopAfterMinutes:
    """Stops once ``clock()`` (seconds) reaches ``minutes`` (0 = no limit)."""

    def __init__(self, name: str, minutes: float, clock: Callable[[], float], what: str) -> None:
        self.name, self.minutes, self.clock, self.what = name, float(minutes), clock, what

    def __call__(self, env_steps: int) -> str | None:
        if self.minutes > 0 and self.clock() >= 60.0 * self.minutes:
            return f"{self.what} {self.minutes} min"
        return None


class EveryMinutes:
    """Calls ``on_fire`` once ``minutes`` of wall-clock (``clock``, s) have passed since the last
    firing or :meth:`restart` (0 = never); never stops the loop.

    Why a clock and not a step count: a hard kill (SIGKILL, power cut) loses everything
    since the last checkpoint, and only a time interval bounds that loss whatever the
    machine's speed or load. Not saved in the checkpoint: a resumed run counts afresh.
    """

    def __init__(self, name: str, minutes: float, on_fire: Callable[[], object],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.name, self.minutes, self.on_fire, self.clock = name, float(minutes), on_fire, clock
        self.last = clock()

    def restart(self) -> None:
        """The interval counts from now (a checkpoint was just written by another rule)."""
        self.last = self.clock()

    def __call__(self, env_steps: int) -> str | None:
        if self.minutes <= 0 or self.clock() - self.last < 60.0 * self.minutes:
            return None
        self.on_fire()
        self.restart()  # from the end of the write: the loss bound is the interval
        return None


Schedule = EveryNSteps | StopAfterMinutes | EveryMinutes


def first_stop(schedules: list[Schedule], env_steps: int) -> str | None:
    """Run the schedules in order; the first stop reason ends the round (later ones do not run)."""
    for s in schedules:
        reason = s(env_steps)
        if reason:
            return reason
    return None
