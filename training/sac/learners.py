"""Where each agent's SAC learns: in the trainer's process, or in a process of its own.

Why: training time is SB3's gradient steps (docs/training.md), the two agents' learners
are independent given their replay buffers, and the machine has two cores. A
:class:`ProcessLearner` runs the vehicle's ``SAC.train()`` in a child process while the
trainer trains the pedestrian's, in lockstep: the child gets the transitions collected
since its last call, both train, the child sends back its actor's weights before the
next step. The acting actor is therefore never behind the one a single process would
have (no policy lag); the price is one pipe round trip per training call.

Why own random streams: SB3 draws its minibatches from numpy's global generator and
its actions from torch's. Shared by two learners in one process, the draws of one
depend on the other's, so moving a learner to another process would change both. With
``learner_rng = "own"`` each learner has its own (torch, numpy) state, swapped in for its
``train()`` and out after it, and the trainer's own draws (the stochastic actions)
keep the process's global state: results are the same bit for bit whether the learners
share a process or not (tests/test_learners.py). ``"shared"`` is the behaviour of runs
made before (both learners and the acting on the process's global state, in that order).
Covers the CPU generators; on a GPU, CUDA's generator stays shared.
"""

from __future__ import annotations

import io
import multiprocessing as mp
import signal
import time
import traceback
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.save_util import load_from_zip_file, recursive_setattr

from pedmujoco.envs.env import VEH
from training.runfolder.agents import AgentSpaces, save_model_atomic
from training.runfolder.run_dir import RunError

RngState = tuple[torch.Tensor, Any]
"""(torch.get_rng_state(), np.random.get_state()): one learner's random stream."""


def global_rng() -> RngState:
    return torch.get_rng_state(), np.random.get_state()  # noqa: NPY002 - SB3 samples from it


def set_global_rng(st: RngState) -> None:
    torch.set_rng_state(st[0])
    np.random.set_state(st[1])  # noqa: NPY002 - SB3 samples from it


def learner_stream(seed: int, agent_index: int) -> RngState:
    """A learner's own stream, from the run's seed and the agent; the global state is left as it was."""
    ss = np.random.SeedSequence([seed, 3, agent_index])
    saved = global_rng()
    torch.manual_seed(int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))
    np.random.seed(ss.generate_state(4))  # noqa: NPY002 - the legacy generator SB3 uses
    st = global_rng()
    set_global_rng(saved)
    return st


def _train(model: SAC, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None:
    model.num_timesteps = env_steps
    model._update_current_progress_remaining(env_steps, total_steps)
    model.train(gradient_steps=gradient_steps, batch_size=batch_size)


def _add_all(model: SAC, tr: dict[str, np.ndarray]) -> None:
    buf = model.replay_buffer
    assert buf is not None  # SB3 builds it in _setup_model
    for i in range(len(tr["reward"])):
        buf.add(tr["obs"][i], tr["next_obs"][i], tr["action"][i], tr["reward"][i:i + 1],
                tr["terminal"][i:i + 1], [{}])


def _save(model: SAC, zip_path: Path, buffer_path: Path | None) -> None:
    model.save(zip_path)
    if buffer_path is not None:
        model.save_replay_buffer(buffer_path)


def _model_bytes(model: SAC) -> tuple[bytes, bytes]:
    z, b = io.BytesIO(), io.BytesIO()
    model.save(z)
    model.save_replay_buffer(b)
    return z.getvalue(), b.getvalue()


def load_into(model: SAC, zip_bytes: bytes, buffer_bytes: bytes) -> None:
    """Make ``model`` (in place: its logger and the objects holding it stay) what ``zip_bytes``
    and ``buffer_bytes`` saved: parameters, optimiser states, entropy coefficient, counters
    and replay buffer."""
    data, params, variables = load_from_zip_file(io.BytesIO(zip_bytes), device=model.device)
    model.set_parameters(params, exact_match=True, device=model.device)
    for name, value in (variables or {}).items():
        recursive_setattr(model, f"{name}.data", value.data)
    assert data is not None  # load_data=True (the default) always returns it
    model._n_updates = int(data["_n_updates"])
    model.num_timesteps = int(data["num_timesteps"])
    model.load_replay_buffer(io.BytesIO(buffer_bytes))


class Learner(Protocol):
    model: SAC  # the acting model: its actor is always the learner's current one
    remote: bool  # trains in a process of its own

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: float,
            terminal: bool) -> None: ...

    def start_train(self, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None: ...

    def finish_train(self) -> None: ...

    def rng_state(self) -> RngState | None: ...

    def save(self, zip_path: Path, buffer_path: Path | None) -> None: ...

    def save_model(self, path: Path) -> None: ...

    def close(self, keep: bool) -> None: ...


class LocalLearner:
    """The agent's SAC in the trainer's process; ``rng`` None = the shared global streams."""

    remote = False

    def __init__(self, model: SAC, rng: RngState | None) -> None:
        self.model, self.rng = model, rng

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: float,
            terminal: bool) -> None:
        buf = self.model.replay_buffer
        assert buf is not None
        buf.add(obs, next_obs, action, np.array([reward]), np.array([terminal]), [{}])

    def start_train(self, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None:
        if self.rng is None:
            _train(self.model, env_steps, total_steps, gradient_steps, batch_size)
            return
        outside = global_rng()
        set_global_rng(self.rng)
        try:
            _train(self.model, env_steps, total_steps, gradient_steps, batch_size)
        finally:
            self.rng = global_rng()
            set_global_rng(outside)

    def finish_train(self) -> None:
        pass

    def rng_state(self) -> RngState | None:
        return self.rng

    def save(self, zip_path: Path, buffer_path: Path | None) -> None:
        _save(self.model, zip_path, buffer_path)

    def save_model(self, path: Path) -> None:
        save_model_atomic(self.model, path)

    def close(self, keep: bool) -> None:
        pass


class ProcessLearner:
    """The agent's SAC trained in a child process (see the module doc); ``model`` here is
    the acting copy, whose actor the child updates after every training call. ``close(keep=True)``
    brings the child's whole state (critics, optimisers, buffer) back into ``model``."""

    remote = True

    def __init__(self, model: SAC, rng: RngState, spaces: tuple[gym.spaces.Box, gym.spaces.Box],
                 torch_threads: int, name: str) -> None:
        self.model, self.name = model, name
        ctx = mp.get_context("forkserver")  # a clean child: no fork of a process running torch
        ctx.set_forkserver_preload([__name__])
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=serve, args=(child,), daemon=True, name=f"learner-{name}")
        self.proc.start()
        child.close()
        self.pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]] = []
        self._busy = False
        self.cpu_s = 0.0  # the child's CPU seconds so far (the trainer's CPU clock adds them)
        zip_bytes, buffer_bytes = _model_bytes(model)
        self._call(("init", zip_bytes, buffer_bytes, spaces, str(model.device), rng, torch_threads))

    # --- the pipe ---------------------------------------------------------------------
    def _send(self, msg: tuple[Any, ...]) -> None:
        try:
            self.conn.send(msg)
        except (BrokenPipeError, ConnectionResetError, OSError) as e:
            raise self._died() from e

    def _recv(self) -> Any:
        try:
            kind, value, self.cpu_s = self.conn.recv()
        except (EOFError, ConnectionResetError, OSError) as e:
            raise self._died() from e
        if kind == "error":
            raise RunError(f"the {self.name}'s learner process failed:\n{value}")
        return value

    def _call(self, msg: tuple[Any, ...]) -> Any:
        self._send(msg)
        return self._recv()

    def _died(self) -> RunError:
        self.proc.join(timeout=1.0)
        return RunError(f"the {self.name}'s learner process (pid {self.proc.pid}) ended unexpectedly "
                        f"(exit code {self.proc.exitcode}); resume the run from its last checkpoint")

    # --- the learner --------------------------------------------------------------------
    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: float,
            terminal: bool) -> None:
        # Copies: the trainer's arrays may be reused before the next training call sends these.
        self.pending.append((np.array(obs), np.array(next_obs), np.array(action), float(reward),
                             bool(terminal)))

    def _flush(self) -> dict[str, np.ndarray]:
        p, self.pending = self.pending, []
        if not p:
            return {}
        return {"obs": np.stack([t[0] for t in p]), "next_obs": np.stack([t[1] for t in p]),
                "action": np.stack([t[2] for t in p]), "reward": np.array([t[3] for t in p]),
                "terminal": np.array([t[4] for t in p])}

    def start_train(self, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None:
        self._send(("train", self._flush(), env_steps, total_steps, gradient_steps, batch_size))
        self._busy = True

    def finish_train(self) -> None:
        if not self._busy:
            return
        self._busy = False
        actor, logged, n_updates = self._recv()
        self.model.actor.load_state_dict({k: torch.as_tensor(v) for k, v in actor.items()})
        self.model._n_updates = n_updates
        for k, v in logged.items():
            self.model.logger.record(k, v)

    def rng_state(self) -> RngState | None:
        self.finish_train()
        return self._call(("rng",))  # type: ignore[no-any-return]

    def save(self, zip_path: Path, buffer_path: Path | None) -> None:
        self.finish_train()
        self._call(("save", self._flush(), str(zip_path), None if buffer_path is None else str(buffer_path)))

    def save_model(self, path: Path) -> None:
        self.finish_train()
        self._call(("save_model", self._flush(), str(path)))

    def close(self, keep: bool) -> None:
        """End the child; ``keep``: first load its whole state into ``model``."""
        try:
            if keep and self.proc.is_alive():
                self.finish_train()
                zip_bytes, buffer_bytes, rng = self._call(("state", self._flush()))
                load_into(self.model, zip_bytes, buffer_bytes)
                self.final_rng: RngState | None = rng
            if self.proc.is_alive():
                try:
                    self.conn.send(("close",))
                except OSError:
                    pass
        finally:
            self.proc.join(timeout=10.0)
            if self.proc.is_alive():
                self.proc.terminate()
                self.proc.join(timeout=5.0)
            self.conn.close()


def serve(conn: Any) -> None:
    """The child's loop: one SAC, its buffer and its stream; answers the trainer until told to
    close or until the trainer is gone (the pipe's end: a killed trainer leaves no orphan)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trainer decides when to stop
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    model: SAC | None = None
    c0 = time.process_time()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        kind = msg[0]
        if kind == "close":
            return
        try:
            if kind == "init":
                _, zip_bytes, buffer_bytes, spaces, device, rng, threads = msg
                torch.set_num_threads(int(threads))
                model = SAC.load(io.BytesIO(zip_bytes), env=AgentSpaces(*spaces), device=device)
                model.load_replay_buffer(io.BytesIO(buffer_bytes))
                model.set_logger(configure(None, []))
                set_global_rng(rng)
                reply: Any = None
            else:
                assert model is not None, "init first"
                if kind in ("train", "save", "save_model", "state") and msg[1]:
                    _add_all(model, msg[1])
                if kind == "train":
                    _train(model, *msg[2:])
                    reply = ({k: v.detach().cpu().numpy() for k, v in model.actor.state_dict().items()},
                             dict(model.logger.name_to_value), int(model._n_updates))
                elif kind == "rng":
                    reply = global_rng()
                elif kind == "save":
                    _save(model, Path(msg[2]), None if msg[3] is None else Path(msg[3]))
                    reply = None
                elif kind == "save_model":
                    save_model_atomic(model, Path(msg[2]))
                    reply = None
                elif kind == "state":
                    reply = (*_model_bytes(model), global_rng())
                else:
                    raise ValueError(f"unknown request {kind!r}")
            conn.send(("ok", reply, time.process_time() - c0))
        except Exception:  # noqa: BLE001 - reported to the trainer, which raises it
            try:
                conn.send(("error", traceback.format_exc(), time.process_time() - c0))
            except OSError:
                return


def start_processes(learners: dict[str, Learner], cfg: Any, spaces: dict[str, Any]) -> dict[str, Learner]:
    """``cfg.learner_processes`` 2: the vehicle's learner moves to a child process (its state
    goes with it); otherwise the learners as they are."""
    out = dict(learners)
    lv = out[VEH]
    if cfg.learner_processes == 2 and not getattr(lv, "remote", False):
        rng = lv.rng_state()
        if rng is None:
            raise RunError("learner_processes 2 needs each learner's own random stream (learner_rng 'own')")
        out[VEH] = ProcessLearner(lv.model, rng, spaces[VEH], cfg.torch_threads, VEH)
    return out


def stop_processes(learners: dict[str, Learner], keep: bool) -> dict[str, Learner]:
    """End every learner's child process; ``keep``: its whole state comes back into the
    trainer's model first (the trainer then holds the run as a single process would)."""
    out = dict(learners)
    for a, lr in learners.items():
        if isinstance(lr, ProcessLearner):
            lr.close(keep)
            out[a] = LocalLearner(lr.model, getattr(lr, "final_rng", None) if keep else None)
    return out
