"""The DUT files as they are upstream: where the data folder is, each clip's files, and
the raw trajectory CSVs read and checked cell by cell.

Why its own module: the checks name file, row and column, because a bad cell would
otherwise end up as a silent outlier in fitting; they, the folder layout and the default
folder are what changes when the upstream data does, and the reader (``data.readers.dut``),
the offset estimate (``data.readers.dut_offset``) and ``python -m data.plot`` all find
their files here.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from data.canonical.load import MAX_SPEED, DataFormatError
from data.readers.sources import DUT

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_ROOT = PROJECT_ROOT / ".." / "shared" / "data" / "dut"
ENV_VAR = DUT.env_var  # "PEDMUJOCO_DUT"
PED_COLUMNS = ("id", "frame", "label", "x_est", "y_est", "vx_est", "vy_est")
VEH_COLUMNS = ("id", "frame", "label", "x_est", "y_est", "psi_est", "vel_est")


def resolve_root(root: str | os.PathLike[str] | None = None) -> Path:
    """``root`` if given, else ``$PEDMUJOCO_DUT``, else ``../shared/data/dut``."""
    given = root is not None or bool(os.environ.get(ENV_VAR))
    if root is None:
        root = os.environ.get(ENV_VAR) or DEFAULT_ROOT
    p = Path(root)
    if not (p / "trajectories_filtered").is_dir():
        raise FileNotFoundError(DUT.missing_message(p, given, "trajectories_filtered/"))
    return p.resolve()


def clip_files(root: Path, clip: int) -> dict[str, Path]:
    t = root / "trajectories_filtered"
    return {
        "ped": t / f"intersection_{clip:02d}_traj_ped_filtered.csv",
        "veh": t / f"intersection_{clip:02d}_traj_veh_filtered.csv",
        "ratio": root / "ratios" / f"intersection_{clip:02d}_ratio_pixel2meter.txt",
        "background": root / "backgrounds" / f"intersection_{clip:02d}_background_GSOC.png",
    }


def available_clips(root: Path) -> list[int]:
    return sorted(
        int(p.name.split("_")[1]) for p in (root / "trajectories_filtered").glob("*_ped_*.csv")
    )


def read_raw(path: Path, kind: str) -> dict[int, dict[str, np.ndarray]]:
    """Raw DUT CSV -> {track id: column arrays}, validated (file, row, column named)."""
    cols = PED_COLUMNS if kind == "ped" else VEH_COLUMNS
    out: dict[int, dict[str, list[float]]] = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader, [])]
        for c in cols:
            if c not in header:
                raise DataFormatError(f"{path}: row 1, column {c!r}: missing column")
        idx = {c: header.index(c) for c in cols}
        last: dict[int, int] = {}
        for row, rec in enumerate(reader, start=2):
            if len(rec) != len(header):
                raise DataFormatError(f"{path}: row {row}: {len(rec)} fields, header has {len(header)}")
            label = rec[idx["label"]].strip()
            if label != kind:
                raise DataFormatError(
                    f"{path}: row {row}, column 'label': unknown agent {label!r} (expected {kind!r})"
                )
            vals: dict[str, float] = {}
            for c in cols:
                if c == "label":
                    continue
                try:
                    v = float(rec[idx[c]])
                except ValueError:
                    raise DataFormatError(
                        f"{path}: row {row}, column {c!r}: not a number: {rec[idx[c]]!r}"
                    ) from None
                if not math.isfinite(v):
                    raise DataFormatError(f"{path}: row {row}, column {c!r}: not finite ({v})")
                vals[c] = v
            speed_col = "vx_est" if kind == "ped" else "vel_est"
            speed = math.hypot(vals["vx_est"], vals["vy_est"]) if kind == "ped" else abs(vals["vel_est"])
            if speed > MAX_SPEED:
                raise DataFormatError(
                    f"{path}: row {row}, column {speed_col!r}: speed {speed:.1f} m/s > {MAX_SPEED}"
                )
            tid = int(vals["id"])
            fr = int(vals["frame"])
            if tid in last and fr <= last[tid]:
                raise DataFormatError(
                    f"{path}: row {row}, column 'frame': time does not increase "
                    f"({last[tid]} -> {fr}) for track {tid}"
                )
            last[tid] = fr
            d = out.setdefault(tid, {c: [] for c in cols if c not in ("id", "label")})
            for c, v in vals.items():
                if c != "id":
                    d[c].append(v)
    return {tid: {c: np.asarray(v) for c, v in d.items()} for tid, d in out.items()}


def ratio(root: Path, clip: int) -> float:
    """Pixels per metre of a clip's background."""
    return float(clip_files(root, clip)["ratio"].read_text().split()[0])
