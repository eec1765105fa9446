"""Behavioural-cloning baseline: settings, training pipeline, CLI (paper, "Behavioural cloning model").

``python -m training.bc --data PATH --out DIR`` writes into DIR

- ``bc.json``     format, variant "NC", dt, feature and action names, the scaling,
                  network shape, training settings and the loss summary (:mod:`training.bc.folder`);
- ``bc_state.pt`` ``{"pedestrian": state_dict, "vehicle": state_dict}`` (torch);
- ``losses.csv``  per-epoch training (and held-out) loss of both nets;
- ``loss_curves.png`` the loss curves (paper, Fig. "Training loss curves").

The nets and the policy are :mod:`training.bc.model`; ``load_bc(DIR)`` (in
:mod:`training.bc.folder`) returns the policy. Its one-step and closed-loop errors
(``report.json``) are written by ``python -m fitting.bc_eval --data PATH --bc DIR``.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import torch

from data.canonical.load import InteractionSet, load_set
from data.derived.pair_sim import sim_config_for
from data.derived.splits import kfold_pairs
from pedmujoco.sim.batch import SimConfig
from pedmujoco.tools.atomic import atomic_write_bytes
from pedmujoco.tools.destinations import check_out_folder
from pedmujoco.tools.figures import save_figure
from pedmujoco.tools.settings_cli import add_fields
from training.bc.folder import BC_JSON, FORMAT, STATE_FILE, is_bc_dir, load_bc, save_bc
from training.bc.model import BCPolicy, TrainResult, train_net
from training.bc.samples import build_samples, validate_set
from training.runfolder.run_dir import refuse_run_folder

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["FORMAT", "BCConfig", "bc_sim_config", "fit_bc", "is_bc_dir", "load_bc", "losses_csv", "main",
           "plot_losses", "run"]


@dataclass(frozen=True)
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
    """If >= 0: hold out this fold of ``data.derived.splits.kfold_pairs`` and keep the weights
    with the lowest held-out loss (stop after ``patience`` epochs without improvement)."""
    n_folds: int = 3
    """Folds over pairs for the early stop (the paper's Discussion uses three)."""
    patience: int = 0
    """Epochs without held-out improvement before stopping; 0 = run all epochs, keep the best."""
    seed: int = 0
    """Seed of the weight initialisation and of the (deterministic) fold split."""
    threads: int = 1
    """torch CPU threads; 1 is fastest for nets this small."""


def plot_losses(results: dict[str, TrainResult], path: Path) -> None:
    """Training (and held-out) loss per epoch of both nets, log scale (paper's Fig. loss)."""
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
    save_figure(fig, path, dpi=130)


def losses_csv(results: dict[str, TrainResult]) -> bytes:
    """``losses.csv``: one row per agent and epoch, the training and (if held out) validation loss."""
    f = io.StringIO()
    w = csv.writer(f)
    w.writerow(["agent", "epoch", "train_loss", "val_loss"])
    for agent, r in results.items():
        for e, tl in enumerate(r.train_loss):
            w.writerow([agent, e + 1, f"{tl:.8g}", f"{r.val_loss[e]:.8g}" if e < len(r.val_loss) else ""])
    return f.getvalue().encode()


def holdout_split(s: InteractionSet, fold: int, n_folds: int, seed: int) -> tuple[list[int], list[int]]:
    """(train, held-out) pair indices of fold ``fold`` of ``data.derived.splits.kfold_pairs``."""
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
    simcfg = bc_sim_config(s)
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
    """The CLI: load, train, save, plot; returns the training summary. The errors of the
    trained policy are ``python -m fitting.bc_eval`` (fitting's job, with its rollout code)."""
    if not cfg.data or not cfg.out:
        raise ValueError("--data and --out are required")
    refuse_run_folder(cfg.out, "--out")
    check_out_folder(cfg.out, "--out")  # before the (long) training: new or empty, writable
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
    atomic_write_bytes(out / "losses.csv", losses_csv(results))
    plot_losses(results, out / "loss_curves.png")
    return training


def bc_sim_config(s: InteractionSet) -> SimConfig:
    """The simulator of the data set's site at its dt, long enough for its longest pair."""
    return sim_config_for(s, float(s.dt), max(len(p) for p in s.pairs))


def parse_args(argv: Sequence[str] | None = None) -> BCConfig:
    ap = argparse.ArgumentParser(prog="python -m training.bc", description=__doc__.split("\n")[0])
    add_fields(ap, BCConfig, required=("data", "out"))
    return BCConfig(**vars(ap.parse_args(argv)))


def main(argv: Sequence[str] | None = None) -> int:
    cfg = parse_args(argv)
    try:
        training = run(cfg)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for agent, t in training.items():
        print(f"{agent}: {t['epochs_run']} epochs in {t['seconds']:.1f} s, "
              f"final training loss {t['final_train_loss']:.4g} (standardised MSE)")
    print(f"wrote {cfg.out}/{BC_JSON}, {STATE_FILE}, losses.csv, loss_curves.png; errors of the policy: "
          f"python -m fitting.bc_eval --data {cfg.data} --bc {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
