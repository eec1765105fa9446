"""The behavioural-cloning nets and the policy they make (paper, Methods "Behavioural cloning model").

Two MLPs (2 x 64, ReLU), one per agent, map NC observation features to NC actions,
trained with MSE and Adam (lr 1e-3), full batch on the CPU. :class:`BCPolicy` is a
deterministic ``pedmujoco.envs.policy.JointPolicy`` on the env's normalised NC observations,
so the evaluator rolls it out exactly like an RL policy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pedmujoco.sim.batch import SimConfig
from pedmujoco.task.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.task.variants import Variant
from training.bc.samples import NC, PED_FEATURES, VEH_FEATURES, action_bounds


def make_mlp(n_in: int, n_out: int, hidden: int = 64) -> nn.Sequential:
    """The paper's BC net: two hidden layers of ``hidden`` units with ReLU."""
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, n_out))


@dataclass(frozen=True)
class Scaling:
    """Per-column standardisation ``(x - mean) / std`` of a net's inputs and outputs.

    Inputs have very different units (s, m, m/s, rad), so the nets see standardised
    features; outputs are standardised too so that the MSE weighs the pedestrian's
    speed and heading change alike. Means and stds come from the training rows.
    """

    x_mean: tuple[float, ...]
    x_std: tuple[float, ...]
    y_mean: tuple[float, ...]
    y_std: tuple[float, ...]

    @staticmethod
    def fit(x: np.ndarray, y: np.ndarray) -> Scaling:
        def std(a: np.ndarray) -> np.ndarray:
            s = a.std(axis=0)
            return np.where(s > 1e-8, s, 1.0)  # a constant column is centred, not divided by 0

        return Scaling(tuple(x.mean(0).tolist()), tuple(std(x).tolist()),
                       tuple(y.mean(0).tolist()), tuple(std(y).tolist()))

    def sx(self, x: np.ndarray) -> np.ndarray:
        return (x - np.asarray(self.x_mean)) / np.asarray(self.x_std)

    def sy(self, y: np.ndarray) -> np.ndarray:
        return (y - np.asarray(self.y_mean)) / np.asarray(self.y_std)

    def unsy(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(self.y_mean) + z * np.asarray(self.y_std)


class TrainResult:
    """A trained net with its scaling and per-epoch losses (standardised MSE)."""

    def __init__(self, net: nn.Sequential, scaling: Scaling, train_loss: list[float],
                 val_loss: list[float], best_epoch: int, seconds: float) -> None:
        self.net, self.scaling = net, scaling
        self.train_loss, self.val_loss = train_loss, val_loss
        self.best_epoch, self.seconds = best_epoch, seconds


def train_net(x: np.ndarray, y: np.ndarray, epochs: int, lr: float = 1e-3, hidden: int = 64,
              seed: int = 0, val: tuple[np.ndarray, np.ndarray] | None = None, patience: int = 0,
              batch_size: int = 0) -> TrainResult:
    """Fit one MLP by MSE with Adam. Full batch by default: with a few thousand rows one
    epoch is one gradient step, so 15,000 epochs take seconds on one core.

    With ``val``, the weights of the epoch with the lowest held-out loss are kept
    (early stopping); ``patience > 0`` also stops the loop after that many epochs
    without improvement.
    """
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    if len(x) < 2:
        raise ValueError(f"need at least 2 training rows, got {len(x)}")
    sc = Scaling.fit(x, y)
    xt = torch.as_tensor(sc.sx(x), dtype=torch.float32)
    yt = torch.as_tensor(sc.sy(y), dtype=torch.float32)
    vt = None if val is None else (torch.as_tensor(sc.sx(val[0]), dtype=torch.float32),
                                   torch.as_tensor(sc.sy(val[1]), dtype=torch.float32))
    # Own seed for the initialisation without touching the caller's global torch state.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = make_mlp(x.shape[1], y.shape[1], hidden)
        order_gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.MSELoss()
    bs = len(xt) if batch_size <= 0 else min(batch_size, len(xt))
    train_loss: list[float] = []
    val_loss: list[float] = []
    best, best_epoch, best_state = math.inf, epochs - 1, None
    t0 = time.perf_counter()
    for epoch in range(epochs):
        net.train()
        perm = torch.arange(len(xt)) if bs == len(xt) else torch.randperm(len(xt), generator=order_gen)
        total = 0.0
        for start in range(0, len(xt), bs):
            b = perm[start:start + bs]
            opt.zero_grad()
            loss = loss_fn(net(xt[b]), yt[b])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        train_loss.append(total / len(xt))
        if vt is not None:
            with torch.no_grad():
                vl = float(loss_fn(net(vt[0]), vt[1]))
            val_loss.append(vl)
            if vl < best:
                best, best_epoch = vl, epoch
                best_state = {k: v.clone() for k, v in net.state_dict().items()}
            elif patience > 0 and epoch - best_epoch >= patience:
                break
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    return TrainResult(net, sc, train_loss, val_loss, best_epoch, time.perf_counter() - t0)


class BCPolicy:
    """Deterministic NC joint policy from two BC nets (``pedmujoco.envs.policy.JointPolicy``).

    Takes the env's normalised NC observations, maps them back to physical features
    with the env's own ``Normaliser``, and returns physical actions clipped to the NC
    action Box. ``deterministic`` is accepted and ignored: BC has no noise.
    """

    variant: Variant
    dt: float

    def __init__(self, ped_net: nn.Module, ped_scaling: Scaling, veh_net: nn.Module,
                 veh_scaling: Scaling, dt: float, config: SimConfig | None = None) -> None:
        self.variant = NC
        self.dt = float(dt)
        self.ped_net, self.veh_net = ped_net.eval(), veh_net.eval()
        self.ped_scaling, self.veh_scaling = ped_scaling, veh_scaling
        cfg = config or SimConfig(dt=self.dt)
        # The observations are scaled by the extent it is simulated in (a leeds road is 110 m
        # long), so they are read back with the same tables.
        self.ped_norm = Normaliser(pedestrian_features(NC, cfg.extent))
        self.veh_norm = Normaliser(vehicle_features(NC, cfg.extent))
        self._plo, self._phi, self._vlo, self._vhi = action_bounds(cfg)

    @staticmethod
    def _run(net: nn.Module, sc: Scaling, x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            z = net(torch.as_tensor(sc.sx(x), dtype=torch.float32)).numpy().astype(np.float64)
        return sc.unsy(z)

    def act_raw(self, ped_feat: np.ndarray, veh_feat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Physical features (N, 7), (N, 9) -> clipped physical actions (N, 2), (N, 1)."""
        a_p = np.clip(self._run(self.ped_net, self.ped_scaling, np.atleast_2d(ped_feat)),
                      self._plo, self._phi)
        a_v = np.clip(self._run(self.veh_net, self.veh_scaling, np.atleast_2d(veh_feat)),
                      self._vlo, self._vhi)
        return a_p, a_v

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray,
            deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        obs_ped, obs_veh = np.atleast_2d(obs_ped), np.atleast_2d(obs_veh)
        for name, o, k in (("obs_ped", obs_ped, len(PED_FEATURES)), ("obs_veh", obs_veh, len(VEH_FEATURES))):
            if o.shape[-1] != k:
                raise ValueError(f"BCPolicy.act: {name} has {o.shape[-1]} features, NC has {k}")
        return self.act_raw(self.ped_norm.denormalise(obs_ped), self.veh_norm.denormalise(obs_veh))
