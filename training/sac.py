"""``python -m training.sac --variant VMC``: SAC training of the pedestrian and the driver at once.

Two Stable-Baselines3 ``SAC`` models, one per agent, fed from the same joint episodes
(paper, "Reinforcement learning algorithm"; DESIGN.md section 3). The episodes run
``n_envs`` at a time through :class:`pedmujoco.sim.BatchSim` (the core of
``CrossingEnv``), so each batched step makes one actor call per agent. Every live
agent's transition goes into its own model's replay buffer, and both models are
trained by their own ``SAC.train()`` in the same loop: no SAC code here, no frozen
phases, no repeated ``learn()`` calls (which would reset SB3's state).

The run folder holds ``config.json`` (every setting, the seed, the variant, the site
geometry, package versions), ``pedestrian.zip`` / ``vehicle.zip`` (SB3 format),
``progress.csv``, ``eval.csv``, ``reward_curve.png`` and ``checkpoint/`` (models,
replay buffers and the exact loop state, written atomically), so ``--resume DIR``
continues the run as if it had not stopped.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import pickle
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from pedmujoco.atomic import atomic_write_bytes, atomic_write_text
from pedmujoco.env import PED, VEH, action_spaces
from pedmujoco.geometry import SiteGeometry
from pedmujoco.scene import CrossingScene
from pedmujoco.sim import BatchSim, EpisodeDraws, SimConfig, draw_episode
from pedmujoco.start_states import EmbeddedStartSampler, StartSampler
from pedmujoco.variants import get_variant
from training.config import RESUMABLE, TrainConfig, build_parser, config_from_args, explicit_overrides

RUN_FORMAT = "pedmujoco-sac-run"
RUN_FORMAT_VERSION = 1
AGENTS = (PED, VEH)
CHECKPOINT = "checkpoint"
_RECENT = 100  # episodes in the live success/collision rates of the progress bar
PROGRESS_FIELDS = ("env_steps", "wall_s", "cpu_s", "episodes", "grad_steps", "ped_return", "veh_return",
                   "success_rate", "collision_rate", "ped_first", "veh_first", "window_episodes")
EVAL_FIELDS = ("env_steps", "wall_s", "cpu_s", "grad_steps", "success_rate", "collision_rate",
               "ped_goal_rate", "veh_goal_rate", "ped_return", "veh_return", "ped_first", "veh_first")


class RunError(ValueError):
    """Bad input to a training run (settings, --out, --resume, --data)."""


# ------------------------------------------------------------------------- small helpers
def write_csv(path: Path, fields_: Sequence[str], rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields_), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(path, buf.getvalue())


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("numpy", "torch", "stable_baselines3", "mujoco", "gymnasium", "pettingzoo", "scipy",
                "filterpy", "pedmujoco"):
        try:
            out[pkg] = metadata.version(pkg.replace("_", "-"))
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    try:
        root = Path(__file__).resolve().parents[1]
        out["git_commit"] = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                                           capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = "unknown"
    return out


class AgentSpaces(gym.Env):
    """A single-agent stand-in holding one agent's spaces, so SB3 can build its SAC.

    It is never stepped: transitions come from the joint episodes of the trainer."""

    def __init__(self, obs_space: gym.spaces.Box, act_space: gym.spaces.Box) -> None:
        self.observation_space = obs_space
        self.action_space = act_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        return np.zeros(self.observation_space.shape or (), np.float32), {}

    def step(self, action):  # type: ignore[no-untyped-def]
        raise RuntimeError("AgentSpaces is a stand-in for SB3; the trainer steps the joint episodes")


def agent_spaces(cfg: TrainConfig, sim_cfg: SimConfig) -> dict[str, tuple[gym.spaces.Box, gym.spaces.Box]]:
    v = get_variant(cfg.variant)
    probe = BatchSim(1, v, sim_cfg)
    acts = action_spaces(v, sim_cfg)
    return {
        PED: (gym.spaces.Box(0.0, 1.0, (len(probe.ped_norm.names),), np.float32), acts[PED]),
        VEH: (gym.spaces.Box(0.0, 1.0, (len(probe.veh_norm.names),), np.float32), acts[VEH]),
    }


def _ent_coef(cfg: TrainConfig) -> str | float:
    return cfg.ent_coef if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)


def make_model(cfg: TrainConfig, obs_space: gym.spaces.Box, act_space: gym.spaces.Box,
               seed: int) -> SAC:
    return SAC(
        "MlpPolicy", AgentSpaces(obs_space, act_space),
        learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size, batch_size=cfg.batch_size,
        gamma=cfg.gamma, tau=cfg.tau, ent_coef=_ent_coef(cfg), learning_starts=0,
        policy_kwargs={"net_arch": list(cfg.net_arch)}, seed=seed, device="cpu", verbose=0,
    )


# ------------------------------------------------------------------------- data / site
@dataclass
class Site:
    sim_cfg: SimConfig
    sampler: StartSampler
    data_info: dict[str, Any] = field(default_factory=dict)


def load_site(cfg: TrainConfig) -> Site:
    """Embedded start states and default geometry, or a data set's KDE and its site."""
    if not cfg.data:
        sim_cfg = SimConfig()
        return Site(sim_cfg, EmbeddedStartSampler(sim_cfg.geometry))
    path = Path(cfg.data)
    if not path.is_file():
        raise RunError(f"--data {path}: no such file")
    from data.canonical import load_set
    from data.kde import StartStateKDE

    try:
        s = load_set(path)
        kde = StartStateKDE.from_set(s)
    except ValueError as e:  # DataFormatError is a ValueError and names file/row/column
        raise RunError(f"--data {path}: not a valid canonical data set: {e}") from e
    sim_cfg = SimConfig(geometry=s.site)
    if abs(s.dt - sim_cfg.dt) > 1e-9:
        print(f"note: data set dt {s.dt} s differs from the control step {sim_cfg.dt} s; "
              "only its start states are used", file=sys.stderr)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return Site(sim_cfg, kde, {"path": str(path.resolve()), "sha256": digest, "source": s.source,
                               "pairs": len(s), "site": s.site.to_dict()})


# ------------------------------------------------------------------------- run folder
def default_out(cfg: TrainConfig) -> Path:
    return Path("runs") / f"{cfg.variant}-{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def check_new_out(out: Path) -> None:
    """``--out`` must be new or empty: nothing of another run is ever overwritten."""
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} exists and is not a folder; nothing was overwritten")
    if out.is_dir() and any(out.iterdir()):
        what = "files"
        cj = out / "config.json"
        if cj.exists():
            try:
                c = json.loads(cj.read_text())
                what = f"a run (variant {c.get('variant')}, seed {c.get('settings', {}).get('seed')})"
            except (OSError, json.JSONDecodeError):
                what = "a run (unreadable config.json)"
        raise RunError(f"--out {out} already holds {what}; nothing was overwritten. Use "
                       f"--resume {out} to continue that run, or choose a new --out")


def read_run_config(run_dir: Path) -> dict[str, Any]:
    cj = Path(run_dir) / "config.json"
    if not cj.is_file():
        raise RunError(f"{run_dir}: not a run folder (no config.json)")
    try:
        d = json.loads(cj.read_text())
    except json.JSONDecodeError as e:
        raise RunError(f"{cj}: bad JSON at line {e.lineno}: {e.msg}") from e
    if d.get("format") != RUN_FORMAT:
        raise RunError(f"{cj}: format {d.get('format')!r}, expected {RUN_FORMAT!r}")
    for key in ("variant", "settings", "sim"):
        if key not in d:
            raise RunError(f"{cj}: missing key {key!r}")
    return d


def run_config_dict(cfg: TrainConfig, site: Site, spaces_: dict) -> dict[str, Any]:
    sc = site.sim_cfg
    return {
        "format": RUN_FORMAT, "format_version": RUN_FORMAT_VERSION,
        "variant": cfg.variant, "seed": cfg.seed, "settings": cfg.to_dict(),
        "sim": {"dt": sc.dt, "max_time": sc.max_time, "geometry": sc.geometry.to_dict()},
        "data": site.data_info or None,
        "observations": {a: int(spaces_[a][0].shape[0]) for a in AGENTS},
        "actions": {a: {"low": spaces_[a][1].low.tolist(), "high": spaces_[a][1].high.tolist()}
                    for a in AGENTS},
        "tensorboard": find_spec("tensorboard") is not None,
        "versions": package_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def sim_config_from_run(d: dict[str, Any], where: str) -> SimConfig:
    s = d["sim"]
    return SimConfig(dt=float(s["dt"]), max_time=float(s["max_time"]),
                     geometry=SiteGeometry.from_dict(s["geometry"], where=f"{where}: sim.geometry"))


# ------------------------------------------------------------------------- trainer
class Timers:
    """Wall-clock per phase of the loop (the profile the benchmark reports), seconds."""

    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    def add(self, name: str, dt: float) -> None:
        self.t[name] = self.t.get(name, 0.0) + dt


class Trainer:
    """The collection-and-training loop over N parallel joint episodes."""

    def __init__(self, cfg: TrainConfig, out: Path, site: Site, resume: bool = False,
                 progress: bool = True) -> None:
        self.cfg, self.out, self.site = cfg, Path(out), site
        self.progress = progress
        self.variant = get_variant(cfg.variant)
        torch.set_num_threads(cfg.torch_threads)
        sc = site.sim_cfg
        self.scene = CrossingScene(sc.geometry, sc.dims)
        self.sim = BatchSim(cfg.n_envs, self.variant, sc, self.scene)
        self.spaces = agent_spaces(cfg, sc)
        self.timers = Timers()
        n = cfg.n_envs
        # Loop state (all of it goes into the checkpoint).
        self.env_steps = 0
        self.episodes = 0
        self.wall_s = 0.0
        self.cpu_s = 0.0  # process CPU seconds: the time an unloaded machine would need
        self.master = np.random.default_rng(cfg.seed)  # one seed per training episode
        self.warmup_rng = np.random.default_rng([cfg.seed, 1])  # uniform warm-up actions
        self.ret = {PED: np.zeros(n), VEH: np.zeros(n)}
        self.goal_step = {PED: np.full(n, -1), VEH: np.full(n, -1)}
        self.recent: deque[dict[str, float]] = deque(maxlen=_RECENT)
        self.window: list[dict[str, float]] = []
        self.progress_rows: list[dict[str, Any]] = []
        self.eval_rows: list[dict[str, Any]] = []
        self.next_log = cfg.log_every
        self.next_eval = cfg.eval_every
        self.next_ckpt = cfg.checkpoint_every
        self.next_rerun = cfg.rerun_every
        self.stop_reason = ""
        self._t_start = time.perf_counter()
        self._c_start = time.process_time()
        self._eval_draws = self._make_eval_draws()
        self.eval_sim = BatchSim(cfg.eval_episodes, self.variant, sc, self.scene)
        if resume:
            self._load_checkpoint()
        else:
            self.models = {a: make_model(cfg, *self.spaces[a], seed=cfg.seed + k)
                           for k, a in enumerate(AGENTS)}
            for i in range(n):
                self._reset_slot(i)
        for a in AGENTS:
            self._set_logger(a)
        self.obs = dict(zip(AGENTS, self.sim.observe(), strict=True))

    # --- models --------------------------------------------------------------------
    def _set_logger(self, agent: str) -> None:
        """SB3's logger: TensorBoard when installed, otherwise records kept in memory only."""
        formats = ["tensorboard"] if find_spec("tensorboard") is not None else []
        folder = str(self.out / "tensorboard" / agent) if formats else None
        self.models[agent].set_logger(configure(folder, formats))

    def grad_steps(self) -> int:
        return int(self.models[PED]._n_updates)

    # --- episodes ------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator) -> EpisodeDraws:
        return draw_episode(rng, self.site.sampler, self.site.sim_cfg.max_steps)

    def _reset_slot(self, i: int) -> None:
        seed = int(self.master.integers(2**63))
        self.sim.reset_one(i, self._draw(np.random.default_rng(seed)))
        for a in AGENTS:
            self.ret[a][i] = 0.0
            self.goal_step[a][i] = -1

    def _make_eval_draws(self) -> list[EpisodeDraws]:
        """Fixed start states for every evaluation, from a stream no training episode uses."""
        rng = np.random.default_rng([self.cfg.seed, 2])
        return [self._draw(np.random.default_rng(int(rng.integers(2**63))))
                for _ in range(self.cfg.eval_episodes)]

    # --- acting --------------------------------------------------------------------
    def _scaled_actions(self, agent: str, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions in SB3's [-1, 1] space (what the replay buffer stores)."""
        with torch.no_grad():
            t = torch.as_tensor(obs, dtype=torch.float32)
            return self.models[agent].actor(t, deterministic=deterministic).numpy().astype(np.float64)

    def _physical(self, agent: str, scaled: np.ndarray) -> np.ndarray:
        return self.models[agent].policy.unscale_action(scaled)

    # --- one batched step -----------------------------------------------------------
    def step(self) -> None:
        sim, cfg = self.sim, self.cfg
        t0 = time.perf_counter()
        live = ~sim.ended
        was_live = {PED: live & ~sim.ped_done, VEH: live & ~sim.veh_done}
        scaled: dict[str, np.ndarray] = {}
        for a in AGENTS:
            dim = self.spaces[a][1].shape[0]
            if self.env_steps < cfg.learning_starts:
                scaled[a] = self.warmup_rng.uniform(-1.0, 1.0, (cfg.n_envs, dim))
            else:
                scaled[a] = self._scaled_actions(a, self.obs[a], deterministic=False)
        t1 = time.perf_counter()
        info = sim.step(self._physical(PED, scaled[PED]), self._physical(VEH, scaled[VEH]))
        nxt = dict(zip(AGENTS, sim.observe(), strict=True))
        t2 = time.perf_counter()
        rewards = {PED: info.ped_reward, VEH: info.veh_reward}
        dones = {PED: info.ped_done, VEH: info.veh_done}
        for a in AGENTS:
            # Terminal (no bootstrap) when the agent left for a goal or a collision; a time-limit
            # truncation keeps bootstrapping, as SB3's TimeLimit handling does.
            terminal = dones[a] & ~info.truncated
            buf = self.models[a].replay_buffer
            assert buf is not None  # SB3 builds it in _setup_model
            for i in np.flatnonzero(was_live[a]):
                buf.add(self.obs[a][i], nxt[a][i], scaled[a][i], np.array([rewards[a][i]]),
                        np.array([terminal[i]]), [{}])
            self.ret[a] += np.where(was_live[a], rewards[a], 0.0)
        t3 = time.perf_counter()
        now = self.sim.steps
        for a, arrived in ((PED, sim.ped_done & ~sim.collided), (VEH, sim.veh_done & ~sim.collided)):
            newly = arrived & (self.goal_step[a] < 0)
            self.goal_step[a][newly] = now[newly]
        for slot in np.flatnonzero(info.ended).tolist():
            self._record_episode(slot)
            self._reset_slot(slot)
        if info.ended.any():
            o_ped, o_veh = sim.observe()
            nxt = {PED: o_ped, VEH: o_veh}
        self.obs = nxt
        self.env_steps += cfg.n_envs
        t4 = time.perf_counter()
        self.timers.add("act", t1 - t0)
        self.timers.add("simulate", t2 - t1)
        self.timers.add("replay_add", t3 - t2)
        self.timers.add("episode_reset", t4 - t3)

    def _record_episode(self, i: int) -> None:
        s = self.sim
        gp, gv = self.goal_step[PED][i], self.goal_step[VEH][i]
        ep = {
            "ped_return": float(self.ret[PED][i]), "veh_return": float(self.ret[VEH][i]),
            "success": float(gp >= 0 and gv >= 0 and not s.collided[i]),
            "collision": float(s.collided[i]),
            "ped_first": float(gp >= 0 and (gv < 0 or gp < gv)),
            "veh_first": float(gv >= 0 and (gp < 0 or gv < gp)),
        }
        self.recent.append(ep)
        self.window.append(ep)
        self.episodes += 1

    def train(self) -> None:
        t0 = time.perf_counter()
        for a in AGENTS:
            m = self.models[a]
            m.num_timesteps = self.env_steps
            m._update_current_progress_remaining(self.env_steps, self.cfg.steps)
            m.train(gradient_steps=self.cfg.gradient_steps, batch_size=self.cfg.batch_size)
        self.timers.add("gradient", time.perf_counter() - t0)

    # --- evaluation -----------------------------------------------------------------
    def evaluate(self) -> dict[str, Any]:
        """Deterministic actions on the fixed evaluation start states, all at once."""
        t0 = time.perf_counter()
        row = evaluate_policy_batch(self.eval_sim, self._eval_draws,
                                    lambda a, o: self._physical(a, self._scaled_actions(a, o, True)))
        row.update(env_steps=self.env_steps, wall_s=self.wall_now(), cpu_s=self.cpu_now(),
                   grad_steps=self.grad_steps())
        self.eval_rows.append(row)
        write_csv(self.out / "eval.csv", EVAL_FIELDS, self.eval_rows)
        self.timers.add("evaluate", time.perf_counter() - t0)
        return row

    def record_rerun(self) -> Path:
        """Deterministic rollouts of the current policies, as a rerun recording (pedmujoco.record)."""
        t0 = time.perf_counter()
        from pedmujoco.record import record_rollouts
        from pedmujoco.trace import run_episode
        from training.policy import SACJointPolicy

        pol = SACJointPolicy(self.models[PED], self.models[VEH], self.variant, self.site.sim_cfg,
                             self.out, {})
        traces = [run_episode(pol, seed=k, start_state=self._eval_draws[k].start,
                              config=self.site.sim_cfg)
                  for k in range(min(self.cfg.rerun_rollouts, len(self._eval_draws)))]
        path = record_rollouts(traces, self.out / "rerun" / f"step_{self.env_steps:09d}.rrd",
                               recording_name=f"{self.cfg.variant} seed {self.cfg.seed} "
                                              f"step {self.env_steps}")
        self.timers.add("rerun", time.perf_counter() - t0)
        return path

    # --- logging --------------------------------------------------------------------
    def wall_now(self) -> float:
        return self.wall_s + (time.perf_counter() - self._t_start)

    def cpu_now(self) -> float:
        return self.cpu_s + (time.process_time() - self._c_start)

    def log_row(self) -> None:
        w = self.window or list(self.recent)
        mean = lambda k: float(np.mean([e[k] for e in w])) if w else float("nan")  # noqa: E731
        row = {"env_steps": self.env_steps, "wall_s": self.wall_now(), "cpu_s": self.cpu_now(),
               "episodes": self.episodes,
               "grad_steps": self.grad_steps(), "ped_return": mean("ped_return"),
               "veh_return": mean("veh_return"), "success_rate": mean("success"),
               "collision_rate": mean("collision"), "ped_first": mean("ped_first"),
               "veh_first": mean("veh_first"), "window_episodes": len(self.window)}
        self.progress_rows.append(row)
        self.window = []
        for a in AGENTS:
            lg = self.models[a].logger
            for k in ("ped_return", "veh_return", "success_rate", "collision_rate"):
                lg.record(f"rollout/{k}", row[k])
            lg.dump(self.env_steps)
        write_csv(self.out / "progress.csv", PROGRESS_FIELDS, self.progress_rows)

    def write_outputs(self) -> None:
        write_csv(self.out / "progress.csv", PROGRESS_FIELDS, self.progress_rows)
        write_csv(self.out / "eval.csv", EVAL_FIELDS, self.eval_rows)
        plot_reward_curve(self.out / "reward_curve.png", self.progress_rows, self.eval_rows,
                          title=f"{self.cfg.variant}, seed {self.cfg.seed}")
        for a in AGENTS:
            save_model_atomic(self.models[a], self.out / f"{a}.zip")

    # --- checkpoints ----------------------------------------------------------------
    def _state(self) -> dict[str, Any]:
        sim_state = {k: v for k, v in self.sim.__dict__.items() if k != "scene"}
        return {
            "env_steps": self.env_steps, "episodes": self.episodes, "wall_s": self.wall_now(),
            "cpu_s": self.cpu_now(),
            "master": self.master.bit_generator.state, "warmup": self.warmup_rng.bit_generator.state,
            "sim": sim_state, "ret": self.ret, "goal_step": self.goal_step,
            "recent": list(self.recent), "window": self.window,
            "progress_rows": self.progress_rows, "eval_rows": self.eval_rows,
            "next_log": self.next_log, "next_eval": self.next_eval, "next_ckpt": self.next_ckpt,
            "next_rerun": self.next_rerun,
            "torch_rng": torch.get_rng_state(), "np_global_rng": np.random.get_state(),  # noqa: NPY002 (SB3 state)
            "timers": self.timers.t,
        }

    def save_checkpoint(self) -> None:
        """Write everything to a fresh folder, then swap it in: never half a checkpoint."""
        t0 = time.perf_counter()
        tmp = Path(tempfile.mkdtemp(prefix=f".{CHECKPOINT}.", dir=self.out))
        try:
            for a in AGENTS:
                self.models[a].save(tmp / f"{a}.zip")
                self.models[a].save_replay_buffer(tmp / f"{a}_buffer.pkl")
            with open(tmp / "state.pkl", "wb") as f:
                pickle.dump(self._state(), f, protocol=pickle.HIGHEST_PROTOCOL)
            final, old = self.out / CHECKPOINT, self.out / f"{CHECKPOINT}.old"
            if final.exists():
                if old.exists():
                    shutil.rmtree(old)
                os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.write_outputs()
        self.timers.add("checkpoint", time.perf_counter() - t0)

    def _load_checkpoint(self) -> None:
        ck = self.out / CHECKPOINT
        if not (ck / "state.pkl").exists():
            ck = self.out / f"{CHECKPOINT}.old"
        if not (ck / "state.pkl").exists():
            raise RunError(f"--resume {self.out}: no checkpoint in it (checkpoint/state.pkl)")
        self.models = {}
        for a in AGENTS:
            m = SAC.load(ck / f"{a}.zip", env=AgentSpaces(*self.spaces[a]), device="cpu")
            m.load_replay_buffer(ck / f"{a}_buffer.pkl")
            self.models[a] = m
        with open(ck / "state.pkl", "rb") as f:
            st = pickle.load(f)  # noqa: S301 - our own checkpoint
        self.env_steps, self.episodes, self.wall_s = st["env_steps"], st["episodes"], st["wall_s"]
        self.cpu_s = st.get("cpu_s", 0.0)
        self.master.bit_generator.state = st["master"]
        self.warmup_rng.bit_generator.state = st["warmup"]
        self.sim.__dict__.update(st["sim"])
        self.ret, self.goal_step = st["ret"], st["goal_step"]
        self.recent = deque(st["recent"], maxlen=_RECENT)
        self.window = st["window"]
        self.progress_rows, self.eval_rows = st["progress_rows"], st["eval_rows"]
        self.next_log, self.next_eval, self.next_ckpt = st["next_log"], st["next_eval"], st["next_ckpt"]
        self.next_rerun = st.get("next_rerun", self.cfg.rerun_every)
        torch.set_rng_state(st["torch_rng"])
        np.random.set_state(st["np_global_rng"])  # noqa: NPY002 - SB3 samples its buffer from it
        self.timers.t = dict(st.get("timers", {}))

    # --- the loop -------------------------------------------------------------------
    def run(self) -> str:
        """Train until ``steps`` (or a stop rule); returns why it stopped."""
        cfg = self.cfg
        self._t_start, self._c_start = time.perf_counter(), time.process_time()
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.steps, initial=min(self.env_steps, cfg.steps), unit="step",
                       dynamic_ncols=True, desc=f"{cfg.variant} seed {cfg.seed}")
        batch_step = self.env_steps // cfg.n_envs
        try:
            while self.env_steps < cfg.steps:
                self.step()
                batch_step += 1
                if self.env_steps > cfg.learning_starts and batch_step % cfg.train_every == 0:
                    self.train()
                if bar is not None:
                    bar.update(cfg.n_envs)
                if self.env_steps >= self.next_log:
                    self.next_log += cfg.log_every
                    self.log_row()
                    if bar is not None and self.recent:
                        r = list(self.recent)
                        bar.set_postfix(success=f"{np.mean([e['success'] for e in r]):.2f}",
                                        collision=f"{np.mean([e['collision'] for e in r]):.2f}",
                                        eval=f"{self.eval_rows[-1]['success_rate']:.2f}"
                                        if self.eval_rows else "-")
                if cfg.rerun_every and self.env_steps >= self.next_rerun:
                    self.next_rerun += cfg.rerun_every
                    self.record_rerun()
                if self.env_steps >= self.next_eval:
                    self.next_eval += cfg.eval_every
                    row = self.evaluate()
                    if cfg.stop_success > 0 and row["success_rate"] >= cfg.stop_success:
                        self.stop_reason = f"evaluation success {row['success_rate']:.3f} >= " \
                                           f"{cfg.stop_success}"
                        break
                if cfg.max_minutes > 0 and self.wall_now() >= 60.0 * cfg.max_minutes:
                    self.stop_reason = f"time limit {cfg.max_minutes} min"
                    break
                if cfg.max_cpu_minutes > 0 and self.cpu_now() >= 60.0 * cfg.max_cpu_minutes:
                    self.stop_reason = f"CPU-time limit {cfg.max_cpu_minutes} min"
                    break
                if self.env_steps >= self.next_ckpt:
                    self.next_ckpt += cfg.checkpoint_every
                    self.save_checkpoint()
            else:
                self.stop_reason = f"reached {cfg.steps} steps"
        except KeyboardInterrupt:
            self.stop_reason = "interrupted"
            print(f"\ninterrupted at {self.env_steps} steps: writing a checkpoint...", file=sys.stderr)
        finally:
            if bar is not None:
                bar.close()
        if self.window:  # the curve ends where training stopped
            self.log_row()
        self.wall_s, self._t_start = self.wall_now(), time.perf_counter()
        self.cpu_s, self._c_start = self.cpu_now(), time.process_time()
        self.save_checkpoint()
        return self.stop_reason


def evaluate_policy_batch(sim: BatchSim, draws: Sequence[EpisodeDraws], act) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """Run len(draws) episodes at once with ``act(agent, obs) -> physical actions``."""
    n = len(draws)
    for i, d in enumerate(draws):
        sim.reset_one(i, d)
    ret = {PED: np.zeros(n), VEH: np.zeros(n)}
    goal = {PED: np.full(n, -1), VEH: np.full(n, -1)}
    while not sim.ended.all():
        o_ped, o_veh = sim.observe()
        was = {PED: ~sim.ended & ~sim.ped_done, VEH: ~sim.ended & ~sim.veh_done}
        info = sim.step(act(PED, o_ped), act(VEH, o_veh))
        ret[PED] += np.where(was[PED], info.ped_reward, 0.0)
        ret[VEH] += np.where(was[VEH], info.veh_reward, 0.0)
        for a, arrived in ((PED, sim.ped_done & ~sim.collided), (VEH, sim.veh_done & ~sim.collided)):
            newly = arrived & (goal[a] < 0)
            goal[a][newly] = sim.steps[newly]
    gp, gv = goal[PED], goal[VEH]
    both = (gp >= 0) & (gv >= 0) & ~sim.collided
    return {
        "success_rate": float(both.mean()), "collision_rate": float(sim.collided.mean()),
        "ped_goal_rate": float((gp >= 0).mean()), "veh_goal_rate": float((gv >= 0).mean()),
        "ped_return": float(ret[PED].mean()), "veh_return": float(ret[VEH].mean()),
        "ped_first": float(((gp >= 0) & ((gv < 0) | (gp < gv))).mean()),
        "veh_first": float(((gv >= 0) & ((gp < 0) | (gv < gp))).mean()),
    }


def save_model_atomic(model: SAC, path: Path) -> None:
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())


def plot_reward_curve(path: Path, rows: list[dict[str, Any]], eval_rows: list[dict[str, Any]],
                      title: str = "") -> None:
    """The paper's "Reward plot": mean episode return per agent against training steps,
    plus success and collision rates (training episodes and evaluations)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if rows:
        x = [r["env_steps"] for r in rows]
        ax1.plot(x, [r["ped_return"] for r in rows], ".-", label="pedestrian")
        ax1.plot(x, [r["veh_return"] for r in rows], ".-", label="vehicle")
        ax2.plot(x, [r["success_rate"] for r in rows], ".-", label="success (training episodes)")
        ax2.plot(x, [r["collision_rate"] for r in rows], ".-", label="collision (training episodes)")
    if eval_rows:
        ax2.plot([r["env_steps"] for r in eval_rows], [r["success_rate"] for r in eval_rows], "o-",
                 label="success (evaluation, deterministic)")
    ax1.set_ylabel("episode return")
    ax1.legend()
    ax1.set_title(title)
    ax2.set_ylabel("rate")
    ax2.set_ylim(-0.02, 1.02)
    ax2.set_xlabel("joint environment steps")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# ------------------------------------------------------------------------- entry points
def start_run(cfg: TrainConfig, out: Path | None = None, progress: bool = False) -> Trainer:
    """A new run in ``out`` (new or empty folder): writes config.json, returns the trainer."""
    out = Path(out) if out is not None else default_out(cfg)
    check_new_out(out)
    site = load_site(cfg)
    out.mkdir(parents=True, exist_ok=True)
    tr = Trainer(cfg, out, site, resume=False, progress=progress)
    atomic_write_text(out / "config.json",
                      json.dumps(run_config_dict(cfg, site, tr.spaces), indent=2) + "\n")
    return tr


def resume_run(run_dir: Path, overrides: dict[str, Any] | None = None,
               progress: bool = False) -> Trainer:
    """Continue ``run_dir``; only the settings in RESUMABLE may be changed."""
    run_dir = Path(run_dir)
    d = read_run_config(run_dir)
    saved = TrainConfig.from_dict(d["settings"], where=str(run_dir / "config.json"))
    merged = saved.to_dict()
    for k, v in (overrides or {}).items():
        old = merged[k] if k != "net_arch" else tuple(merged[k])
        if v != old:
            if k not in RESUMABLE:
                raise RunError(f"--resume {run_dir}: setting {k} is {old!r} in the run, "
                               f"{v!r} given; only {', '.join(RESUMABLE)} may change")
            merged[k] = v
    cfg = TrainConfig.from_dict(merged)
    site = load_site(cfg)
    old_sha = (d.get("data") or {}).get("sha256")
    if old_sha and site.data_info.get("sha256") != old_sha:
        raise RunError(f"--resume {run_dir}: data set {cfg.data} changed since the run started "
                       "(sha256 differs); resuming would train on other start states")
    tr = Trainer(cfg, run_dir, site, resume=True, progress=progress)
    if cfg != saved:
        d["settings"] = cfg.to_dict()
        d.setdefault("resumed", []).append({"time": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                            "from_step": tr.env_steps, "settings": cfg.to_dict()})
        atomic_write_text(run_dir / "config.json", json.dumps(d, indent=2) + "\n")
    return tr


def train(cfg: TrainConfig, out: Path | None = None, progress: bool = False) -> Path:
    """Train a new run to the end; returns its folder."""
    tr = start_run(cfg, out, progress)
    tr.run()
    return tr.out


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        if ns.resume:
            if ns.preset:
                raise RunError("--preset cannot be combined with --resume (the run's settings hold)")
            if ns.out and Path(ns.out).resolve() != Path(ns.resume).resolve():
                raise RunError("--out and --resume name different folders; --resume continues in place")
            tr = resume_run(Path(ns.resume), explicit_overrides(ns), progress=not ns.no_progress)
        else:
            cfg = config_from_args(ns)
            tr = start_run(cfg, Path(ns.out) if ns.out else None, progress=not ns.no_progress)
    except ValueError as e:  # RunError, setting validation, data validation
        print(f"error: {e}", file=sys.stderr)
        return 2
    # SIGTERM (kill) and SIGINT stop cleanly with a checkpoint; SIGINT explicitly too, because a
    # job started in the background (nohup ... &) inherits SIGINT ignored and Python keeps that.
    prev = {s: signal.signal(s, _raise_keyboard_interrupt) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        reason = tr.run()
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
    last = tr.eval_rows[-1] if tr.eval_rows else None
    print(f"{tr.out}: stopped ({reason}) at {tr.env_steps} steps, {tr.grad_steps()} gradient steps "
          f"per agent, {tr.wall_s:.0f} s of training"
          + (f"; last evaluation success {last['success_rate']:.3f}, collisions "
             f"{last['collision_rate']:.3f}" if last else ""))
    if reason == "interrupted":
        print(f"continue with: python -m training.sac --resume {tr.out}", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
