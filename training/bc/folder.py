"""The BC output folder: ``bc.json`` (format, names, scaling, settings) and ``bc_state.pt`` (torch)."""

from __future__ import annotations

import io
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from pedmujoco.sim.batch import SimConfig
from pedmujoco.tools.atomic import atomic_write_bytes, atomic_write_json
from training.bc.model import BCPolicy, Scaling, TrainResult, make_mlp
from training.bc.samples import PED_ACTIONS, PED_FEATURES, VEH_ACTIONS, VEH_FEATURES

FORMAT = "pedmujoco-bc"
FORMAT_VERSION = 1
BC_JSON = "bc.json"
STATE_FILE = "bc_state.pt"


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
