"""Behavioural-cloning baseline (paper, Methods "Behavioural cloning model"; docs/bc.md).

Two MLPs (2 x 64, ReLU), one per agent, map NC observation features to NC actions,
trained with MSE and Adam (lr 1e-3), full batch on the CPU. The result is a
deterministic :class:`BCPolicy` that implements ``pedmujoco.policy.JointPolicy`` on the
env's normalised NC observations, so the evaluator rolls it out exactly like an RL
policy.

``python -m training.bc --data PATH --out DIR`` writes into DIR

- ``bc.json``     format, variant "NC", dt, feature and action names, the scaling,
                  network shape, training settings and the loss summary;
- ``bc_state.pt`` ``{"pedestrian": state_dict, "vehicle": state_dict}`` (torch);
- ``losses.csv``  per-epoch training (and held-out) loss of both nets;
- ``loss_curves.png`` the loss curves (paper, Fig. "Training loss curves");
- ``report.json`` one-step (open-loop) and closed-loop errors on the pairs.

``load_bc(DIR)`` returns the policy.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from data.canonical import InteractionSet, load_set
from pedmujoco.atomic import atomic_write_bytes, atomic_write_json
from pedmujoco.observations import Normaliser, pedestrian_features, vehicle_features
from pedmujoco.params import Population
from pedmujoco.sim import BatchSim, SimConfig, draw_episode
from pedmujoco.start_states import EmbeddedStartSampler, StartState
from pedmujoco.variants import Variant
from training.bc_data import (
    NC,
    PED_ACTIONS,
    PED_FEATURES,
    VEH_ACTIONS,
    VEH_FEATURES,
    BCSamples,
    action_bounds,
    build_samples,
    invert_actions,
    pair_features,
    validate_set,
)

FORMAT = "pedmujoco-bc"
FORMAT_VERSION = 1
BC_JSON = "bc.json"
STATE_FILE = "bc_state.pt"
AGENTS = ("pedestrian", "vehicle")


# ----------------------------------------------------------------------------- settings


@dataclass
class BCConfig:
    """Settings of one BC run; all of them are written to bc.json."""

    data: str = ""
    """Canonical interaction CSV (its .meta.json beside it)."""
    out: str = ""
    """Output folder (created)."""
    ped_epochs: int = 200
    """Full-batch epochs of the pedestrian net (paper: 200)."""
    veh_epochs: int = 15000
    """Full-batch epochs of the vehicle net (paper: 15,000)."""
    lr: float = 1e-3
    """Adam learning rate (paper: 0.001)."""
    hidden: int = 64
    """Units in each of the two hidden layers (paper: 64)."""
    batch_size: int = 0
    """Minibatch rows per gradient step; 0 = full batch (one step per epoch)."""
    early_stop_fold: int = -1
    """If >= 0: hold out this fold of ``data.splits.kfold_pairs`` and keep the weights
    with the lowest held-out loss (stop after ``patience`` epochs without improvement)."""
    n_folds: int = 3
    """Folds over pairs for the early stop (the paper's Discussion uses three)."""
    patience: int = 0
    """Epochs without held-out improvement before stopping; 0 = run all epochs, keep the best."""
    seed: int = 0
    """Seed of the weight initialisation and of the (deterministic) fold split."""
    threads: int = 1
    """torch CPU threads; 1 is fastest for nets this small."""


# ----------------------------------------------------------------------------- networks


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


# ----------------------------------------------------------------------------- the policy


class BCPolicy:
    """Deterministic NC joint policy from two BC nets (``pedmujoco.policy.JointPolicy``).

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
        self.ped_norm = Normaliser(pedestrian_features(NC))
        self.veh_norm = Normaliser(vehicle_features(NC))
        cfg = config or SimConfig(dt=self.dt)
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


# ----------------------------------------------------------------------------- save / load


def save_bc(out: str | os.PathLike[str], ped: TrainResult, veh: TrainResult, dt: float,
            extra: dict[str, Any] | None = None) -> Path:
    """Write ``bc_state.pt`` then ``bc.json`` (the json last: its presence marks a complete folder)."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save({"pedestrian": ped.net.state_dict(), "vehicle": veh.net.state_dict()}, buf)
    atomic_write_bytes(d / STATE_FILE, buf.getvalue())
    hidden = int(ped.net[0].out_features)  # type: ignore[arg-type]  # nn.Linear
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "variant": "NC",
        "dt": float(dt),
        "state_file": STATE_FILE,
        "network": {"hidden": [hidden, hidden], "activation": "relu"},
        "features": {"pedestrian": list(PED_FEATURES), "vehicle": list(VEH_FEATURES)},
        "actions": {"pedestrian": list(PED_ACTIONS), "vehicle": list(VEH_ACTIONS)},
        "units": {"pedestrian": ["m/s", "rad per step"], "vehicle": ["m/s^2"]},
        "scaling": {"pedestrian": asdict(ped.scaling), "vehicle": asdict(veh.scaling)},
        **(extra or {}),
    }
    atomic_write_json(d / BC_JSON, meta)
    return d


def is_bc_dir(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is a BC output folder (it holds ``bc.json``)."""
    return (Path(path) / BC_JSON).is_file()


def load_bc(path: str | os.PathLike[str], config: SimConfig | None = None) -> BCPolicy:
    """Load a BC folder written by :func:`save_bc` as a :class:`BCPolicy`."""
    d = Path(path)
    jp = d / BC_JSON
    if not jp.is_file():
        raise FileNotFoundError(f"{d}: no {BC_JSON}; not a BC output folder")
    meta = json.loads(jp.read_text(encoding="utf-8"))
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{jp}: format {meta.get('format')!r} v{meta.get('format_version')!r}, "
                         f"expected {FORMAT!r} v{FORMAT_VERSION}")
    if meta.get("variant") != "NC":
        raise ValueError(f"{jp}: variant {meta.get('variant')!r}; BC is defined on NC only")
    for agent, names in (("pedestrian", PED_FEATURES), ("vehicle", VEH_FEATURES)):
        if tuple(meta["features"][agent]) != names:
            raise ValueError(f"{jp}: {agent} features {meta['features'][agent]} != current NC "
                             f"features {list(names)}")
    sd = torch.load(d / meta.get("state_file", STATE_FILE), weights_only=True)
    hidden = int(meta["network"]["hidden"][0])
    nets, scs = [], []
    for agent, nin, nout in (("pedestrian", len(PED_FEATURES), len(PED_ACTIONS)),
                             ("vehicle", len(VEH_FEATURES), len(VEH_ACTIONS))):
        net = make_mlp(nin, nout, hidden)
        net.load_state_dict(sd[agent])
        nets.append(net)
        scs.append(Scaling(**{k: tuple(v) for k, v in meta["scaling"][agent].items()}))
    return BCPolicy(nets[0], scs[0], nets[1], scs[1], dt=float(meta["dt"]), config=config)


# ----------------------------------------------------------------------------- evaluation

def sim_config_for(s: InteractionSet) -> SimConfig:
    """The simulator of the data set's site at the data set's dt, long enough for its pairs."""
    horizon = max(len(p) for p in s.pairs)
    cfg = SimConfig(dt=float(s.dt), geometry=s.site)
    if cfg.max_steps < horizon:
        cfg = dataclasses.replace(cfg, max_time=horizon * float(s.dt))
    return cfg


def _new_sim(n: int, starts: Sequence[StartState], cfg: SimConfig) -> BatchSim:
    """BatchSim with NC, episode i started at ``starts[i]``. NC draws nothing that
    matters (no noise, no parameters), so a fixed generator and the midpoint population do."""
    sim = BatchSim(n, NC, cfg)
    rng = np.random.default_rng(0)
    sampler = EmbeddedStartSampler(cfg.geometry)
    pop = Population.midpoint()
    for i, st in enumerate(starts):
        sim.reset_one(i, draw_episode(rng, sampler, cfg.max_steps, population=pop, start=st))
    return sim


class ReplayPolicy:
    """NC joint policy that plays back fixed per-pair action sequences, one step per
    ``act`` call (rows = pairs, as ``fitting.rollout`` orders them with repeats=1); after
    a sequence ends its last action is held."""

    def __init__(self, ped: Sequence[np.ndarray], veh: Sequence[np.ndarray], dt: float) -> None:
        self.variant, self.dt, self.k = NC, float(dt), 0
        self._ped, self._veh = list(ped), list(veh)

    def act(self, obs_ped: np.ndarray, obs_veh: np.ndarray,
            deterministic: bool = True) -> tuple[np.ndarray, np.ndarray]:
        k = self.k
        self.k += 1
        return (np.array([a[min(k, len(a) - 1)] for a in self._ped]),
                np.array([a[min(k, len(a) - 1)] for a in self._veh]))


def closed_loop(s: InteractionSet, policy: Any, pairs: Sequence[int] | None = None,
                cfg: SimConfig | None = None) -> dict[str, float]:
    """Closed-loop ADE/FDE (m) of ``policy`` rolled out from each pair's observed start
    for the pair's whole length, with the evaluator's own code (``fitting.rollout.rollout``,
    one deterministic rollout per pair, finished agents continued at constant velocity;
    ``fitting.metrics.displacement_errors``), so the numbers match ``fitting.evaluate``."""
    from fitting.metrics import displacement_errors
    from fitting.rollout import full_segments, rollout

    idx = list(range(len(s.pairs))) if pairs is None else list(pairs)
    segs = full_segments([s.pairs[i] for i in idx])
    r = rollout(policy, "NC", Population.midpoint(), segs, repeats=1, seed=0,
                config=cfg or sim_config_for(s), deterministic=True)
    d = displacement_errors(r.states, r.real_states(), r.segment)
    return {"ped_ade_m": d.ade_ped, "ped_fde_m": d.fde_ped, "veh_ade_m": d.ade_veh,
            "veh_fde_m": d.fde_veh, "collisions": int(r.collided.sum())}


def one_step(s: InteractionSet, samples: BCSamples, ped_a: np.ndarray, veh_a: np.ndarray,
             cfg: SimConfig | None = None) -> dict[str, float]:
    """Open-loop position error: from every true state k, one NC simulator step with the
    given actions, compared with the observed state k+1 (metres)."""
    cfg = cfg or sim_config_for(s)
    starts, nxt = [], []
    for i, k in zip(samples.pair_index, samples.step, strict=True):
        p = s.pairs[int(i)]
        st = p.start_state(int(k))
        fv = pair_features(p)[1]
        starts.append(st._replace(veh_accel=float(fv["veh_accel"][k])))
        nxt.append((p.ped_x[k + 1], p.ped_y[k + 1], p.veh_x[k + 1]))
    sim = _new_sim(len(starts), starts, cfg)
    sim.step(ped_a, veh_a)
    nx = np.asarray(nxt)
    return {"ped_pos_err_m": float(np.mean(np.hypot(sim.ped_x - nx[:, 0], sim.ped_y - nx[:, 1]))),
            "veh_pos_err_m": float(np.mean(np.abs(sim.veh_x - nx[:, 2])))}


def action_errors(samples: BCSamples, ped_a: np.ndarray, veh_a: np.ndarray) -> dict[str, float]:
    """One-step action MSE per output (physical units^2) and the targets' variance, so
    that 'close to zero' has a scale: R^2 = 1 - mse / var."""
    out: dict[str, float] = {}
    for names, pred, true in ((PED_ACTIONS, ped_a, samples.ped_y), (VEH_ACTIONS, veh_a, samples.veh_y)):
        for j, n in enumerate(names):
            mse = float(np.mean((pred[:, j] - true[:, j]) ** 2))
            var = float(np.var(true[:, j]))
            out[f"{n}_mse"] = mse
            out[f"{n}_var"] = var
            out[f"{n}_r2"] = 1.0 - mse / var if var > 0 else float("nan")
    return out


def evaluate(s: InteractionSet, policy: BCPolicy, pairs: Sequence[int] | None = None) -> dict[str, Any]:
    """One-step (open-loop) and closed-loop errors of ``policy`` on the selected pairs,
    with the replay of the inverted data actions as the floor of both."""
    cfg = sim_config_for(s)
    idx = list(range(len(s.pairs))) if pairs is None else list(pairs)
    smp = build_samples(s, idx, cfg)
    pa, va = policy.act_raw(smp.ped_x, smp.veh_x)
    rep_p, rep_v = smp.ped_y, smp.veh_y
    res: dict[str, Any] = {
        "pairs": [s.pairs[i].pair_id for i in idx],
        "rows": int(len(smp.ped_x)),
        "one_step_actions": action_errors(smp, pa, va),
        "one_step_position": one_step(s, smp, pa, va, cfg),
        "one_step_position_replay": one_step(s, smp, rep_p, rep_v, cfg),
        "actions_clipped_fraction": smp.clipped_fraction,
    }

    inv = [invert_actions(s.pairs[i]) for i in idx]
    lo_p, hi_p, lo_v, hi_v = action_bounds(cfg)
    replay = ReplayPolicy([np.clip(p, lo_p, hi_p) for p, _ in inv],
                          [np.clip(v, lo_v, hi_v) for _, v in inv], policy.dt)
    res["closed_loop"] = closed_loop(s, policy, idx, cfg)
    res["closed_loop_replay"] = closed_loop(s, replay, idx, cfg)
    return res


# ----------------------------------------------------------------------------- figure


def plot_losses(results: dict[str, TrainResult], path: Path) -> None:
    """Training (and held-out) loss per epoch of both nets, log scale (paper's Fig. loss)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, (agent, r) in zip(axes, results.items(), strict=True):
        ax.plot(np.arange(1, len(r.train_loss) + 1), r.train_loss, label="training")
        if r.val_loss:
            ax.plot(np.arange(1, len(r.val_loss) + 1), r.val_loss, label="held-out fold")
            ax.axvline(r.best_epoch + 1, color="grey", ls=":", lw=1, label="kept epoch")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("MSE (standardised actions)")
        ax.set_title(f"{agent} BC model")
        ax.legend(frameon=False)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _losses_csv(results: dict[str, TrainResult]) -> bytes:
    f = io.StringIO()
    w = csv.writer(f)
    w.writerow(["agent", "epoch", "train_loss", "val_loss"])
    for agent, r in results.items():
        for e, tl in enumerate(r.train_loss):
            w.writerow([agent, e + 1, f"{tl:.8g}", f"{r.val_loss[e]:.8g}" if e < len(r.val_loss) else ""])
    return f.getvalue().encode()


# ----------------------------------------------------------------------------- pipeline


def holdout_split(s: InteractionSet, fold: int, n_folds: int, seed: int) -> tuple[list[int], list[int]]:
    """(train, held-out) pair indices of fold ``fold`` of ``data.splits.kfold_pairs``."""
    from data.splits import kfold_pairs  # written concurrently; imported only when used

    folds = list(kfold_pairs(s, n_folds, seed=seed))
    if not 0 <= fold < len(folds):
        raise ValueError(f"--early-stop-fold {fold}: must be in 0..{len(folds) - 1}")
    train, held = folds[fold].train, folds[fold].test
    ids = {p.pair_id: i for i, p in enumerate(s.pairs)}

    def as_idx(v: Sequence[Any]) -> list[int]:  # folds hold Pair objects
        return [ids[x.pair_id] for x in v]

    return as_idx(train), as_idx(held)


def fit_bc(s: InteractionSet, cfg: BCConfig, where: str = "data set"
           ) -> tuple[BCPolicy, dict[str, TrainResult], dict[str, Any]]:
    """Train both nets on ``s`` (all pairs, as in the paper, unless an early-stop fold is
    held out) and return the policy, the training results and the split used."""
    dt = validate_set(s, where)
    torch.set_num_threads(max(1, cfg.threads))
    if cfg.early_stop_fold >= 0:
        train_idx, held_idx = holdout_split(s, cfg.early_stop_fold, cfg.n_folds, cfg.seed)
    else:
        train_idx, held_idx = list(range(len(s.pairs))), []
    simcfg = sim_config_for(s)
    tr = build_samples(s, train_idx, simcfg, where)
    va = build_samples(s, held_idx, simcfg, where) if held_idx else None
    results = {
        "pedestrian": train_net(tr.ped_x, tr.ped_y, cfg.ped_epochs, cfg.lr, cfg.hidden, cfg.seed,
                                None if va is None else (va.ped_x, va.ped_y), cfg.patience,
                                cfg.batch_size),
        "vehicle": train_net(tr.veh_x, tr.veh_y, cfg.veh_epochs, cfg.lr, cfg.hidden, cfg.seed + 1,
                             None if va is None else (va.veh_x, va.veh_y), cfg.patience,
                             cfg.batch_size),
    }
    r_p, r_v = results["pedestrian"], results["vehicle"]
    policy = BCPolicy(r_p.net, r_p.scaling, r_v.net, r_v.scaling, dt, simcfg)
    split = {"train": [s.pairs[i].pair_id for i in train_idx],
             "held_out": [s.pairs[i].pair_id for i in held_idx]}
    return policy, results, split


def run(cfg: BCConfig) -> dict[str, Any]:
    """The CLI: load, train, save, plot, evaluate; returns the report."""
    if not cfg.data or not cfg.out:
        raise ValueError("--data and --out are required")
    s = load_set(cfg.data)
    policy, results, split = fit_bc(s, cfg, where=cfg.data)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    training = {
        agent: {"epochs_run": len(r.train_loss), "kept_epoch": r.best_epoch + 1,
                "final_train_loss": r.train_loss[-1],
                "best_val_loss": min(r.val_loss) if r.val_loss else None,
                "seconds": round(r.seconds, 3)}
        for agent, r in results.items()
    }
    save_bc(out, results["pedestrian"], results["vehicle"], policy.dt,
            extra={"settings": asdict(cfg), "split": split, "training": training,
                   "data": {"path": str(cfg.data), "source": s.source, "pairs": len(s.pairs)}})
    atomic_write_bytes(out / "losses.csv", _losses_csv(results))
    plot_losses(results, out / "loss_curves.png")
    ids = {p.pair_id: i for i, p in enumerate(s.pairs)}
    report: dict[str, Any] = {"training": training, "all_pairs": evaluate(s, policy)}
    if split["held_out"]:
        report["held_out_pairs"] = evaluate(s, policy, [ids[p] for p in split["held_out"]])
    atomic_write_json(out / "report.json", report)
    return report


def _summary(report: dict[str, Any]) -> str:
    lines = []
    for agent, t in report["training"].items():
        lines.append(f"{agent}: {t['epochs_run']} epochs in {t['seconds']:.1f} s, "
                     f"final training loss {t['final_train_loss']:.4g} (standardised MSE)")
    for key in ("all_pairs", "held_out_pairs"):
        if key not in report:
            continue
        r = report[key]
        a, o, orep = r["one_step_actions"], r["one_step_position"], r["one_step_position_replay"]
        c, crep = r["closed_loop"], r["closed_loop_replay"]
        lines.append(f"[{key}: {len(r['pairs'])} pairs, {r['rows']} rows]")
        lines.append("  one-step actions: " + ", ".join(
            f"{n} MSE {a[n + '_mse']:.4g} (R^2 {a[n + '_r2']:.3f})" for n in (*PED_ACTIONS, *VEH_ACTIONS)))
        lines.append(f"  one-step position error: ped {o['ped_pos_err_m']:.3f} m, veh "
                     f"{o['veh_pos_err_m']:.3f} m (replay of data actions: ped "
                     f"{orep['ped_pos_err_m']:.3f} m, veh {orep['veh_pos_err_m']:.3f} m)")
        lines.append(f"  closed loop: ped ADE {c['ped_ade_m']:.3f} m FDE {c['ped_fde_m']:.3f} m, veh ADE "
                     f"{c['veh_ade_m']:.3f} m FDE {c['veh_fde_m']:.3f} m")
        lines.append(f"  closed-loop replay of data actions: ped ADE {crep['ped_ade_m']:.3f} m FDE "
                     f"{crep['ped_fde_m']:.3f} m, veh ADE {crep['veh_ade_m']:.3f} m FDE "
                     f"{crep['veh_fde_m']:.3f} m")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> BCConfig:
    doc = {f.name: (f.default, f.type) for f in fields(BCConfig)}
    ap = argparse.ArgumentParser(prog="python -m training.bc", description=__doc__.split("\n")[0])
    for name, (default, typ) in doc.items():
        typ_fn = {"str": str, "int": int, "float": float}[typ if isinstance(typ, str) else typ.__name__]
        ap.add_argument("--" + name.replace("_", "-"), type=typ_fn, default=default,
                        required=name in ("data", "out"),
                        help=_field_doc(name))
    return BCConfig(**vars(ap.parse_args(argv)))


def _field_doc(name: str) -> str:
    """The attribute docstring of a BCConfig field (read from the source)."""
    import inspect

    src = inspect.getsource(BCConfig).splitlines()
    for i, line in enumerate(src):
        if line.strip().startswith(f"{name}:"):
            doc = []
            for nxt in src[i + 1:]:
                t = nxt.strip()
                doc.append(t.strip('"'))
                if t.endswith('"""'):
                    break
            return " ".join(doc).replace('"""', "").strip()
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        report = run(cfg)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(_summary(report))
    print(f"wrote {cfg.out}/{BC_JSON}, {STATE_FILE}, losses.csv, loss_curves.png, report.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
