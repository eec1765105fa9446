"""What several test modules share: the tiny training settings, the synthetic pairs, and
the artefacts that are slow to make (a tiny trained run), made once per test session.

The builders are plain functions (``from conftest import synthetic_pair``) because
modules call them at import time and inside their own module fixtures; the artefacts
are session fixtures. With ``pytest -n 2`` a session is one xdist worker, so a shared
artefact is made at most once per worker, and only by a worker that runs a test that
asks for it.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from data.canonical.load import InteractionSet, Pair, make_set, write_set
from data.readers import dut_read
from pedmujoco.world.geometry import SiteGeometry

# --------------------------------------------------------------------------- real data

try:
    DUT_ROOT: Path | None = dut_read.resolve_root()
except FileNotFoundError:
    DUT_ROOT = None
needs_dut = pytest.mark.skipif(DUT_ROOT is None, reason="DUT data not found (../shared/data/dut)")
"""Marks a test that reads the real DUT files; they are never in the repository."""

# --------------------------------------------------------------------------- tiny training

TINY_TRAIN: dict[str, Any] = dict(
    n_envs=8, net_arch=(16, 16), batch_size=32, buffer_size=5_000, learning_starts=96, train_every=1,
    gradient_steps=1, eval_every=160, eval_episodes=8, log_every=80, checkpoint_every=10_000)
"""Training settings that run in seconds: 8 envs, a [16, 16] net, training from step 96, an
evaluation of 8 episodes every 160 steps. ``tiny_settings(**changes)`` for a variation."""

TINIER_TRAIN: dict[str, Any] = dict(
    n_envs=4, net_arch=(8,), batch_size=16, buffer_size=1_000, learning_starts=32, gradient_steps=1,
    eval_every=10_000, eval_episodes=4, log_every=64, checkpoint_every=10_000)
"""Smaller still (4 envs, an [8] net, no evaluation in the run) for tests that only need a
run folder that loads."""


def tiny_settings(base: Mapping[str, Any] = TINY_TRAIN, **changes: Any) -> dict[str, Any]:
    """``base`` with ``changes``: the keyword arguments of a tiny ``TrainConfig``."""
    return {**base, **changes}


def tiny_config(base: Mapping[str, Any] = TINY_TRAIN, **changes: Any) -> Any:
    """A ``training.settings.config.TrainConfig`` of ``tiny_settings(base, **changes)``."""
    from training.settings.config import TrainConfig  # torch-free, but keeps collection light

    return TrainConfig(**tiny_settings(base, **changes))


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``tiny_runs(**changes)``: the folder of ``train(tiny_config(**changes))``, trained once
    per session for each distinct setting. Read-only for the tests that share it: a test
    that changes a run copies it first."""
    from training.sac.launch import train

    made: dict[str, Path] = {}

    def get(**changes: Any) -> Path:
        cfg = tiny_config(**changes)
        key = repr(sorted(cfg.to_dict().items()))
        if key not in made:
            made[key] = train(cfg, tmp_path_factory.mktemp("tiny_run") / "run")
        return made[key]

    return get


@pytest.fixture(scope="session")
def tiny_vmc_run(tiny_runs: Callable[..., Path]) -> Path:
    """A tiny VMC run of 240 steps (``TINY_TRAIN``): what the export and the surfaces load."""
    return tiny_runs(variant="VMC", steps=240)


# --------------------------------------------------------------------------- synthetic pairs

META: dict[str, Any] = {"clip": "c", "ped_track_id": 1, "veh_track_id": 2, "time_offset_s": 0.0,
                        "n_others_within_10m": 0}
"""A pair's meta as the extraction writes it (one pedestrian, one vehicle, at the clip's start)."""


def pair_meta(clip: str = "c", ped: int = 1, veh: int = 2, **more: Any) -> dict[str, Any]:
    return {**META, "clip": clip, "ped_track_id": ped, "veh_track_id": veh, **more}


def synthetic_pair(
    pair_id: str = "p0",
    n: int = 81,
    dt: float = 0.1,
    veh_x0: float = 20.0,
    veh_v0: float = 8.0,
    veh_a: float = -1.0,
    ped_x0: float = -1.0,
    ped_y0: float = -4.0,
    ped_v: float = 1.3,
    site: SiteGeometry | None = None,
    *,
    source: str = "synthetic",
    meta: Mapping[str, Any] | None = None,
) -> Pair:
    """A vehicle driving from +x towards the crossing at constant acceleration ``veh_a``
    (m/s^2; its speed floored at 0, its position the exact integral, ``veh_x0 - veh_v0 t``
    when it cruises) and a pedestrian walking straight across (+y) at ``ped_v``; exact
    kinematics, so tests can check derived quantities. ``n`` samples every ``dt`` s."""
    t = np.arange(n) * dt
    if veh_a == 0.0:
        v = np.full(n, veh_v0)
        x = veh_x0 - veh_v0 * t
    else:
        v = np.maximum(veh_v0 + veh_a * t, 0.0)
        x = veh_x0 - np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * dt)])
    return Pair(
        pair_id=pair_id,
        source=source,
        dt=dt,
        site=site or SiteGeometry(),
        t=t,
        ped_x=np.full(n, ped_x0),
        ped_y=ped_y0 + ped_v * t,
        ped_speed=np.full(n, ped_v),
        ped_heading=np.zeros(n),
        veh_x=x,
        veh_y=np.zeros(n),
        veh_speed=v,
        veh_heading=np.full(n, np.pi),
        meta=dict(meta) if meta is not None else pair_meta("c0", crowd_size=1),
    )


def synthetic_set(n_pairs: int = 3) -> InteractionSet:
    """``n_pairs`` synthetic pairs, the last at a site of its own (a 4 m lane)."""
    pairs = [synthetic_pair(f"p{i}", veh_x0=15.0 + i, ped_x0=-1.0 + 0.5 * i) for i in range(n_pairs)]
    pairs[-1] = synthetic_pair("odd_site", site=SiteGeometry(lane_width=4.0, kerb_near_y=-2.5,
                                                             kerb_far_y=2.0))
    return make_set(pairs, "synthetic", 0.1, extra={"note": "test"})


def write_pairs(path: Path, pairs: Sequence[Pair], source: str = "synthetic", dt: float | None = None,
                site: SiteGeometry | None = None, **make: Any) -> Path:
    """``pairs`` as a canonical CSV (with its meta.json) at ``path``; returns ``path``."""
    write_set(make_set(pairs, source, pairs[0].dt if dt is None else dt, site, **make), path)
    return path


def standing_context_pairs(n: int, seed: int, gap: float, veh_speed: tuple[float, float],
                           veh_x: tuple[float, float], ped_x: tuple[float, float],
                           ped_y: tuple[float, float]) -> list[Pair]:
    """``n`` pairs of 2 s (one segment each, dt 0.1 s), drawn in this order per pair from
    ``default_rng(seed)``: the vehicle's speed (m/s) and start x (m), its own pedestrian's x and
    y (m, walking at 1.3 m/s); and one context pedestrian standing on the lane centre ``gap`` m
    ahead of the vehicle's front bumper for the whole pair (the context tests' crowd)."""
    from data.canonical.context import KIND_PED, ContextTracks

    half_length = 2.25  # m, half the vehicle's length (AgentDims)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        v, x0 = rng.uniform(*veh_speed), rng.uniform(*veh_x)
        px, py = rng.uniform(*ped_x), rng.uniform(*ped_y)
        p = synthetic_pair(f"p{k}", 21, 0.1, x0, v, 0.0, px, py, 1.3, meta=pair_meta("c0", k, 100 + k))
        t = np.round(p.t, 9)
        c = ContextTracks(track_id=np.full(len(t), 500 + k), kind=np.full(len(t), KIND_PED), t=t,
                          x=np.full(len(t), x0 - half_length - gap), y=np.zeros(len(t)),
                          speed=np.zeros(len(t)), heading=np.zeros(len(t)))
        out.append(dataclasses.replace(p, context=c))
    return out


def random_crossing(pair_id: str, g: np.random.Generator, n: int = 41, dt: float = 0.1) -> Pair:
    """The study tests' pair: a pedestrian crossing at 1-1.6 m/s; a vehicle braking at
    1.5 m/s^2 (about half the pairs) or cruising at 6-11 m/s from 15-30 m."""
    v0, a = g.uniform(6, 11), g.choice([0.0, -1.5])
    x0 = g.uniform(15, 30)
    ps = g.uniform(1.0, 1.6)
    return synthetic_pair(pair_id, n, dt, veh_x0=x0, veh_v0=v0, veh_a=float(a), ped_x0=g.uniform(-3, 3),
                          ped_y0=g.uniform(-5, -3), ped_v=ps, meta=META)


def random_crossings(path: Path, n_pairs: int, seed: int, dt: float = 0.1, seconds: float = 4.0) -> Path:
    """``n_pairs`` of ``random_crossing`` (``seconds`` long, seeded) written at ``path``."""
    g = np.random.default_rng(seed)
    n = int(round(seconds / dt)) + 1
    return write_pairs(path, [random_crossing(f"p{i}", g, n, dt) for i in range(n_pairs)], dt=dt)


# --------------------------------------------------------------------------- the smoke study


@dataclass(frozen=True)
class SmokeStudy:
    """A finished smoke study and its two data sets (made once per session, read only:
    a test that changes it works on a copy)."""

    main: Path
    """The study's data: 6 random crossings (seed 0)."""
    other: Path
    """The ``--eval-data other=`` set: 4 random crossings (seed 1)."""
    out: Path
    """The finished study folder, run uninterrupted on its own local runtime (2 CPUs)."""

    def argv(self, out: Path, *extra: str) -> list[str]:
        """The study's options with another ``--out``: the same study, continued there."""
        return ["--data", str(self.main), "--variants", "NC,VMC", "--profile", "smoke",
                "--eval-data", f"other={self.other}", "--out", str(out), *extra]

    def command(self, out: Path, *extra: str) -> list[str]:
        return [sys.executable, "-m", "fitting.study", *self.argv(out, *extra)]


@pytest.fixture(scope="session")
def smoke_study(tmp_path_factory: pytest.TempPathFactory) -> SmokeStudy:
    """The reference of tests/test_study.py and tests/test_reliability_study.py: NC and VMC,
    seed 0, 2 folds, one evaluation set (15 tasks). Why one for both modules: a smoke study
    is the slowest thing the suite makes (its evaluation draws the report's figures), and
    each module's interrupted runs need an uninterrupted one to equal; both modules are one
    xdist group, so the session makes it once."""
    d = tmp_path_factory.mktemp("smoke_study")
    s = SmokeStudy(random_crossings(d / "main.csv", 6, 0), random_crossings(d / "other.csv", 4, 1), d / "out")
    r = subprocess.run([*s.command(s.out), "--cpus", "2"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return s
