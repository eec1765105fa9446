"""The canonical interaction format: one CSV per data set plus ``<name>.meta.json``.

Every command (extraction, plotting, KDE, fitting, evaluation) reads this format,
so a data set only has to be converted once. The reader validates every cell and
names the file, row and column of the first problem, because a silent NaN or a
unit slip in real data would otherwise surface much later as a bad fit.
See ``docs/data-format.md`` for the specification.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pedmujoco.atomic import atomic_write_text as _atomic_write_text
from pedmujoco.geometry import SiteGeometry
from pedmujoco.start_states import StartState

FORMAT_NAME = "pedmujoco-interactions"
FORMAT_VERSION = 1

STATE_COLUMNS: tuple[str, ...] = (
    "ped_x",
    "ped_y",
    "ped_speed",
    "ped_heading",
    "veh_x",
    "veh_y",
    "veh_speed",
    "veh_heading",
)
COLUMNS: tuple[str, ...] = ("pair_id", "t", *STATE_COLUMNS)
SPEED_COLUMNS = ("ped_speed", "veh_speed")
MAX_SPEED = 60.0  # m/s; anything faster is a unit error (km/h, px/frame), not a road user
REQUIRED_PAIR_META = (
    "clip",
    "ped_track_id",
    "veh_track_id",
    "time_offset_s",
    "n_others_within_10m",
)
_ID_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_FLOAT_FMT = "{:.6f}"  # micrometres / microradians: fixed so that load -> write is byte-identical
FRAME_NOTE = (
    "crossing frame (docs/design.md \"Frame\"): origin at the crossing point, x along the road, vehicle "
    "lane centre at y=0, vehicle drives from +x towards -x, pedestrian crosses towards +y. "
    "ped_heading: rad from +y, positive towards +x. veh_heading: rad, math convention "
    "(from +x, counter-clockwise) wrapped to [0, 2*pi), so straight approach = pi."
)


class DataFormatError(ValueError):
    """A canonical file (or a raw file a reader converts) breaks the format; the
    message names the file, the row (1-based line number, header = 1) and the column."""


def _where(path: Path | str, row: int | None = None, column: str | None = None) -> str:
    s = str(path)
    if row is not None:
        s += f": row {row}"
    if column is not None:
        s += f", column {column!r}"
    return s


@dataclass(frozen=True, eq=False)
class Pair:
    """One pedestrian-vehicle interaction, sampled every ``dt`` seconds, crossing frame.

    ``t`` is time since the pair's start (s); ``meta["time_offset_s"]`` places it in
    the original clip. Arrays all have the same length.
    """

    pair_id: str
    source: str
    dt: float  # s
    site: SiteGeometry
    t: np.ndarray  # s
    ped_x: np.ndarray  # m
    ped_y: np.ndarray  # m
    ped_speed: np.ndarray  # m/s
    ped_heading: np.ndarray  # rad, from +y, positive towards +x
    veh_x: np.ndarray  # m, vehicle centre
    veh_y: np.ndarray  # m, lateral offset from the lane centre
    veh_speed: np.ndarray  # m/s, magnitude
    veh_heading: np.ndarray  # rad, math convention in [0, 2 pi); pi = towards -x
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        for c in ("t", *STATE_COLUMNS):
            a = np.asarray(getattr(self, c), dtype=float)
            if a.shape != (n,):
                raise ValueError(f"pair {self.pair_id}: {c} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, c, a)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def veh_accel(self) -> np.ndarray:
        """Vehicle acceleration along its direction of travel (m/s^2), central speed
        differences (one-sided at the ends). The evaluator starts rollouts with it, so
        that a braking vehicle in the data is not restarted at constant speed."""
        if len(self.veh_speed) < 2:
            return np.zeros_like(self.veh_speed)
        return np.gradient(self.veh_speed, self.dt)

    def start_state(self, index: int = 0) -> StartState:
        """The true state at sample ``index`` as the simulator's start state."""
        return StartState(
            ped_x=float(self.ped_x[index]),
            ped_y=float(self.ped_y[index]),
            ped_speed=float(self.ped_speed[index]),
            ped_heading=float(self.ped_heading[index]),
            veh_x=float(self.veh_x[index]),
            veh_speed=float(self.veh_speed[index]),
            veh_accel=float(self.veh_accel[index]),
        )

    def slice(self, start: int, stop: int, pair_id: str | None = None) -> Pair:
        """Samples ``start:stop`` with time re-based to 0 and the offset moved into meta."""
        meta = dict(self.meta)
        meta["time_offset_s"] = float(meta.get("time_offset_s", 0.0)) + float(
            self.t[start] - self.t[0]
        )
        cols = {c: getattr(self, c)[start:stop] for c in STATE_COLUMNS}
        t = np.round(np.arange(stop - start) * self.dt, 9)
        return Pair(pair_id or self.pair_id, self.source, self.dt, self.site, t, meta=meta, **cols)


@dataclass(frozen=True, eq=False)
class InteractionSet:
    """All pairs of one data set, with the set-level site (the one simulators use)."""

    source: str
    dt: float  # s
    site: SiteGeometry
    pairs: list[Pair]
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form provenance (e.g. extraction settings and stage counts), kept verbatim."""

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.pairs)

    def by_id(self, pair_id: str) -> Pair:
        for p in self.pairs:
            if p.pair_id == pair_id:
                return p
        raise KeyError(f"no pair {pair_id!r}; known: {[p.pair_id for p in self.pairs][:10]}...")


def meta_path(csv_path: str | os.PathLike[str]) -> Path:
    """``foo.csv`` -> ``foo.meta.json`` (beside it)."""
    p = Path(csv_path)
    stem = p.name[:-4] if p.name.endswith(".csv") else p.name
    return p.with_name(stem + ".meta.json")


# --------------------------------------------------------------------------- writing


def _csv_text(pairs: Iterable[Pair]) -> str:
    lines = [",".join(COLUMNS)]
    for p in pairs:
        if not _ID_RE.match(p.pair_id):
            raise ValueError(f"pair id {p.pair_id!r} must match {_ID_RE.pattern}")
        cols = [p.t, *(getattr(p, c) for c in STATE_COLUMNS)]
        for i in range(len(p)):
            lines.append(",".join([p.pair_id, *(_FLOAT_FMT.format(float(c[i])) for c in cols)]))
    return "\n".join(lines) + "\n"


def _meta_dict(s: InteractionSet) -> dict[str, Any]:
    pairs = []
    for p in s.pairs:
        entry = {"pair_id": p.pair_id, **p.meta}
        if p.site != s.site:
            entry["site"] = p.site.to_dict()
        pairs.append(entry)
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "source": s.source,
        "dt": s.dt,
        "frame": FRAME_NOTE,
        "site": s.site.to_dict(),
        "extra": s.extra,
        "pairs": pairs,
    }


def write_set(s: InteractionSet, csv_path: str | os.PathLike[str]) -> None:
    """Write ``csv_path`` and its ``.meta.json`` atomically (both rendered first)."""
    csv_path = Path(csv_path)
    for p in s.pairs:
        if abs(p.dt - s.dt) > 1e-12:
            raise ValueError(f"pair {p.pair_id}: dt {p.dt} != set dt {s.dt}")
    csv_text = _csv_text(s.pairs)
    meta_text = json.dumps(_meta_dict(s), indent=2, sort_keys=True) + "\n"
    _atomic_write_text(meta_path(csv_path), meta_text)
    _atomic_write_text(csv_path, csv_text)


# --------------------------------------------------------------------------- reading


def _load_meta(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise DataFormatError(f"{path}: meta file missing (it must sit beside the CSV)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DataFormatError(f"{path}: row {e.lineno}, column {e.colno}: bad JSON: {e.msg}") from e
    for key in ("format", "format_version", "source", "dt", "site", "pairs"):
        if key not in meta:
            raise DataFormatError(f"{path}: missing key {key!r}")
    if meta["format"] != FORMAT_NAME or meta["format_version"] != FORMAT_VERSION:
        raise DataFormatError(
            f"{path}: format {meta['format']!r} v{meta['format_version']!r}, expected "
            f"{FORMAT_NAME!r} v{FORMAT_VERSION}"
        )
    if not (isinstance(meta["dt"], (int, float)) and meta["dt"] > 0):
        raise DataFormatError(f"{path}: key 'dt' must be a positive number, got {meta['dt']!r}")
    return meta


def _parse_float(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DataFormatError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise DataFormatError(f"{where}: value {text!r} is not finite")
    return v


def load_set(csv_path: str | os.PathLike[str]) -> InteractionSet:
    """Load and validate a canonical CSV and its meta.json; raise DataFormatError
    naming file, row and column on the first problem."""
    csv_path = Path(csv_path)
    mpath = meta_path(csv_path)
    meta = _load_meta(mpath)
    dt = float(meta["dt"])
    site = SiteGeometry.from_dict(meta["site"], where=f"{mpath}: site")
    entries: dict[str, dict[str, Any]] = {}
    for i, e in enumerate(meta["pairs"]):
        pid = e.get("pair_id")
        if not isinstance(pid, str) or not _ID_RE.match(pid):
            raise DataFormatError(f"{mpath}: pairs[{i}]: bad pair_id {pid!r}")
        missing = [k for k in REQUIRED_PAIR_META if k not in e]
        if missing:
            raise DataFormatError(f"{mpath}: pairs[{i}] ({pid}): missing key(s) {missing}")
        if pid in entries:
            raise DataFormatError(f"{mpath}: pairs[{i}]: duplicate pair_id {pid!r}")
        entries[pid] = e

    if not csv_path.exists():
        raise DataFormatError(f"{csv_path}: file missing")
    rows: dict[str, list[list[float]]] = {}
    order: list[str] = []
    with open(csv_path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise DataFormatError(f"{_where(csv_path, 1)}: empty file, no header")
        header = [h.strip() for h in header]
        for c in COLUMNS:
            if c not in header:
                raise DataFormatError(f"{_where(csv_path, 1, c)}: missing column")
        idx = [header.index(c) for c in COLUMNS]
        last_t: dict[str, float] = {}
        for line_no, rec in enumerate(reader, start=2):
            if len(rec) != len(header):
                raise DataFormatError(
                    f"{_where(csv_path, line_no)}: {len(rec)} fields, header has {len(header)}"
                )
            pid = rec[idx[0]].strip()
            if pid not in entries:
                raise DataFormatError(
                    f"{_where(csv_path, line_no, 'pair_id')}: unknown pair {pid!r} "
                    f"(not listed in {mpath.name})"
                )
            if pid not in rows:
                rows[pid] = []
                order.append(pid)
            elif order[-1] != pid:
                raise DataFormatError(
                    f"{_where(csv_path, line_no, 'pair_id')}: rows of pair {pid!r} are not "
                    "contiguous"
                )
            vals = []
            for c, j in zip(COLUMNS[1:], idx[1:], strict=True):
                v = _parse_float(rec[j], _where(csv_path, line_no, c))
                if c in SPEED_COLUMNS and not (0.0 <= v <= MAX_SPEED):
                    raise DataFormatError(
                        f"{_where(csv_path, line_no, c)}: speed {v} outside [0, {MAX_SPEED}] m/s"
                    )
                vals.append(v)
            t = vals[0]
            if pid in last_t:
                step = t - last_t[pid]
                if step <= 0:
                    raise DataFormatError(
                        f"{_where(csv_path, line_no, 't')}: time does not increase "
                        f"({last_t[pid]} -> {t})"
                    )
                if abs(step - dt) > 1e-3 * dt + 1e-6:
                    raise DataFormatError(
                        f"{_where(csv_path, line_no, 't')}: time step {step:.6f} s != dt {dt}"
                    )
            last_t[pid] = t
            rows[pid].append(vals)
    absent = [pid for pid in entries if pid not in rows]
    if absent:
        raise DataFormatError(f"{mpath}: pair(s) {absent[:5]} listed but have no rows in {csv_path}")

    pairs = []
    for pid in [e["pair_id"] for e in meta["pairs"]]:
        e = dict(entries[pid])
        e.pop("pair_id")
        psite = (
            SiteGeometry.from_dict(e.pop("site"), where=f"{mpath}: pair {pid}: site")
            if "site" in e
            else site
        )
        a = np.asarray(rows[pid], dtype=float)
        cols = {c: a[:, k + 1] for k, c in enumerate(STATE_COLUMNS)}
        pairs.append(Pair(pid, str(meta["source"]), dt, psite, a[:, 0], meta=e, **cols))
    return InteractionSet(
        source=str(meta["source"]), dt=dt, site=site, pairs=pairs, extra=meta.get("extra", {})
    )


def make_set(
    pairs: Sequence[Pair],
    source: str,
    dt: float,
    site: SiteGeometry | None = None,
    extra: Mapping[str, Any] | None = None,
) -> InteractionSet:
    """Build a set; the set-level site defaults to the most common pair site, so the
    simulator uses the geometry most pairs share."""
    if site is None:
        if not pairs:
            site = SiteGeometry()
        else:
            counts: dict[SiteGeometry, int] = {}
            for p in pairs:
                counts[p.site] = counts.get(p.site, 0) + 1
            site = max(counts, key=lambda g: counts[g])
    return InteractionSet(source, dt, site, list(pairs), dict(extra or {}))
