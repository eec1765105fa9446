"""What the human regulariser needs of each transition: the BC policy's action on the simulator's TRUE state.

Why the true state: the agent acts on its belief (noisy, delayed, gaze-limited in VMC),
while BC was fitted on the data's states with perfect perception (docs/bc.md "Inputs and
outputs"); holding the agent's action distribution near BC's at the true state keeps the
perceptual constraints shaping what the agent does with its belief. So the BC inputs are
computed here from ``BatchSim.raw_features`` as training.bc.samples computes them from a
pair (``*_est`` = the true values, ``ped_vx = speed sin(heading)``, ...), once per batched
step for all episodes, and stored with each transition (training.runfolder.hr_loss).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pedmujoco.envs.env import PED, VEH
from pedmujoco.sim.batch import BatchSim
from pedmujoco.sim.config import SimConfig
from training.bc.folder import load_bc
from training.bc.model import BCPolicy
from training.bc.samples import PED_ACTIONS, PED_FEATURES, VEH_ACTIONS, VEH_FEATURES, wrap_angle
from training.runfolder.agents import Spaces
from training.runfolder.hr_loss import bc_pre_tanh_mean

BC_DIMS = {PED: len(PED_ACTIONS), VEH: len(VEH_ACTIONS)}
"""The leading actions of each agent BC gives (speed and heading change; acceleration)."""
_TRUE = {"veh_x_est": "veh_x", "veh_speed_est": "veh_speed", "ped_x_est": "ped_x", "ped_y_est": "ped_y"}
"""NC features that are estimates, and the true state row each is under perfect perception."""


def true_nc_features(sim: BatchSim) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The NC observation features of every episode of ``sim`` from its true state, (N,) each."""
    raw = sim.raw_features()
    heading = wrap_angle(raw["ped_heading"])
    speed = raw["ped_speed"]
    derived = {"ped_heading": heading, "ped_vx_est": speed * np.sin(heading),
               "ped_vy_est": speed * np.cos(heading)}

    def row(name: str) -> np.ndarray:
        return derived[name] if name in derived else raw[_TRUE.get(name, name)]

    return {n: row(n) for n in PED_FEATURES}, {n: row(n) for n in VEH_FEATURES}


def load_hr_bc(path: str, sim_cfg: SimConfig) -> BCPolicy:
    """The BC folder of ``--hr-bc``, checked against the run: every problem is an error naming
    the option and the folder (format, variant, feature names and widths, the time step)."""
    d = Path(path)
    try:
        # Building the nets initialises them from torch's global generator, the stream the
        # trainer's stochastic actions draw from: loading BC must not move it.
        with torch.random.fork_rng(devices=[]):
            policy = load_bc(d, config=sim_cfg)
    except (OSError, ValueError, KeyError, RuntimeError) as e:  # RuntimeError: a net of another width
        raise ValueError(f"--hr-bc {d}: not a usable BC folder: {e}") from e
    for agent, net, names in ((PED, policy.ped_net, PED_FEATURES), (VEH, policy.veh_net, VEH_FEATURES)):
        width = int(net[0].in_features)  # type: ignore[index]  # nn.Sequential of make_mlp
        if width != len(names):
            raise ValueError(f"--hr-bc {d}: the {agent} net takes {width} features, NC has {len(names)}")
    if abs(policy.dt - sim_cfg.dt) > 1e-9:
        raise ValueError(f"--hr-bc {d}: BC was fitted at dt {policy.dt} s, the run simulates "
                         f"dt {sim_cfg.dt} s")
    return policy


class BCTargets:
    """The BC policy of a run's ``--hr-bc`` and each agent's action Box: per batched step,
    every episode's pi_BC pre-tanh mean in that agent's SB3 action units."""

    def __init__(self, path: str, sim_cfg: SimConfig, spaces: Spaces) -> None:
        self.policy = load_hr_bc(path, sim_cfg)
        self.low = {a: spaces[a][1].low[:BC_DIMS[a]].astype(np.float64) for a in (PED, VEH)}
        self.span = {a: spaces[a][1].high[:BC_DIMS[a]].astype(np.float64) - self.low[a] for a in (PED, VEH)}

    def targets(self, sim: BatchSim) -> dict[str, np.ndarray]:
        """(N, bc_dims) per agent: atanh of BC's action on the true state, scaled as SB3 scales
        actions (``2 (a - low) / (high - low) - 1``)."""
        ped, veh = true_nc_features(sim)
        p = self.policy  # through the env's normalisation and back, as BC's training inputs were
        a = dict(zip((PED, VEH), p.act(p.ped_norm(ped), p.veh_norm(veh)), strict=True))
        return {k: bc_pre_tanh_mean(2.0 * (a[k] - self.low[k]) / self.span[k] - 1.0) for k in (PED, VEH)}
