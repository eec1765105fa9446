"""What either kind of learner does to its SB3 ``SAC``: train it at a step, save it, move it as bytes.

Why a module of its own: the learner in the trainer's process (:mod:`training.sac.learners`)
and the one in a child process (:mod:`training.sac.learner_process`) must do these the
same way to the letter, or a run would depend on where its learners live.
"""

from __future__ import annotations

import io
from pathlib import Path

from stable_baselines3 import SAC
from stable_baselines3.common.save_util import load_from_zip_file, recursive_setattr


def train_model(model: SAC, env_steps: int, total_steps: int, gradient_steps: int, batch_size: int) -> None:
    model.num_timesteps = env_steps
    model._update_current_progress_remaining(env_steps, total_steps)
    model.train(gradient_steps=gradient_steps, batch_size=batch_size)


def save_with_buffer(model: SAC, zip_path: Path, buffer_path: Path | None) -> None:
    model.save(zip_path)
    if buffer_path is not None:
        model.save_replay_buffer(buffer_path)


def model_bytes(model: SAC) -> tuple[bytes, bytes]:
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
