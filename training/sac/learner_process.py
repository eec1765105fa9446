"""A learner in a child process: the trainer's handle (``ProcessLearner``) and the child's loop (``serve``).

Lockstep (why a learner has a process of its own: :mod:`training.sac.learners`): each
training call sends the child the transitions collected since the last one; the child
adds them to its replay buffer and trains while the trainer trains the other agent,
then sends back its actor's weights, which the handle loads before the next step.

Both halves in one module: the child is started by pickling ``serve`` by reference and
preloads this module in the forkserver, and the messages the two exchange are defined
by the pair together. A child that dies is an error naming the agent; a trainer that
dies leaves no orphan (the child's pipe ends).
"""

from __future__ import annotations

import io
import multiprocessing as mp
import signal
import time
import traceback
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from training.runfolder.agents import AgentSpaces, save_model_atomic
from training.runfolder.hr_loss import BC_INFO, regularise
from training.runfolder.run_dir import RunError
from training.sac.learner_rng import RngState, global_rng, set_global_rng
from training.sac.model_ops import load_into, model_bytes, save_with_buffer, train_model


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
        self.pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, float, bool, np.ndarray | None]] = []
        self._busy = False
        self.cpu_s = 0.0  # the child's CPU seconds so far (the trainer's CPU clock adds them)
        zip_bytes, buffer_bytes = model_bytes(model)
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
            terminal: bool, bc_mean: np.ndarray | None = None) -> None:
        # Copies: the trainer's arrays may be reused before the next training call sends these.
        self.pending.append((np.array(obs), np.array(next_obs), np.array(action), float(reward),
                             bool(terminal), None if bc_mean is None else np.array(bc_mean)))

    def _flush(self) -> dict[str, np.ndarray]:
        p, self.pending = self.pending, []
        if not p:
            return {}
        out = {"obs": np.stack([t[0] for t in p]), "next_obs": np.stack([t[1] for t in p]),
               "action": np.stack([t[2] for t in p]), "reward": np.array([t[3] for t in p]),
               "terminal": np.array([t[4] for t in p])}
        if p[0][5] is not None:  # the human regulariser's BC targets (all or none of a run's)
            out["bc_mean"] = np.stack([t[5] for t in p])  # type: ignore[misc]
        return out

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


def _add_all(model: SAC, tr: dict[str, np.ndarray]) -> None:
    buf = model.replay_buffer
    assert buf is not None  # SB3 builds it in _setup_model
    bc = tr.get("bc_mean")
    for i in range(len(tr["reward"])):
        buf.add(tr["obs"][i], tr["next_obs"][i], tr["action"][i], tr["reward"][i:i + 1],
                tr["terminal"][i:i + 1], [{} if bc is None else {BC_INFO: bc[i]}])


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
                regularise(model)  # the human regulariser's hook, if the run has one
                set_global_rng(rng)
                reply: Any = None
            else:
                assert model is not None, "init first"
                if kind in ("train", "save", "save_model", "state") and msg[1]:
                    _add_all(model, msg[1])
                if kind == "train":
                    train_model(model, *msg[2:])
                    reply = ({k: v.detach().cpu().numpy() for k, v in model.actor.state_dict().items()},
                             dict(model.logger.name_to_value), int(model._n_updates))
                elif kind == "rng":
                    reply = global_rng()
                elif kind == "save":
                    save_with_buffer(model, Path(msg[2]), None if msg[3] is None else Path(msg[3]))
                    reply = None
                elif kind == "save_model":
                    save_model_atomic(model, Path(msg[2]))
                    reply = None
                elif kind == "state":
                    reply = (*model_bytes(model), global_rng())
                else:
                    raise ValueError(f"unknown request {kind!r}")
            conn.send(("ok", reply, time.process_time() - c0))
        except Exception:  # noqa: BLE001 - reported to the trainer, which raises it
            try:
                conn.send(("error", traceback.format_exc(), time.process_time() - c0))
            except OSError:
                return
