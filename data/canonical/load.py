"""The canonical interaction format: one CSV per data set plus ``<name>.meta.json``;
this module is its loader and its public API.

Every command (extraction, plotting, KDE, fitting, evaluation) reads this format,
so a data set only has to be converted once. The reader validates every cell and
names the file, row and column of the first problem, because a silent NaN or a
unit slip in real data would otherwise surface much later as a bad fit.
See ``docs/data-format.md`` for the specification.

The format's types and constants live in ``data.canonical.format``, the checks the
loader runs in ``data.canonical.checks`` and the writer in ``data.canonical.write``;
every public name is importable from here (``from data.canonical.load import load_set,
write_set, Pair, ...``).
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from data.canonical.checks import (
    T0_TOL,
    check_header,
    check_pair_entry,
    check_value,
    load_meta,
    location,
    parse_float,
    read_text,
)
from data.canonical.context import KINDS, ContextTracks
from data.canonical.context_io import PairSpan, load_context
from data.canonical.format import (
    COLUMNS,
    CONTEXT_FORMAT_VERSION,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAME_NOTE,
    MAX_SPEED,
    REQUIRED_PAIR_META,
    SPEED_COLUMNS,
    STATE_COLUMNS,
    DataFormatError,
    InteractionSet,
    Pair,
    context_path,
    make_set,
    meta_path,
)
from data.canonical.write import check_set_destination, write_set
from pedmujoco.world.geometry import SiteGeometry

__all__ = [
    "COLUMNS",
    "CONTEXT_FORMAT_VERSION",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FRAME_NOTE",
    "MAX_SPEED",
    "REQUIRED_PAIR_META",
    "SPEED_COLUMNS",
    "STATE_COLUMNS",
    "DataFormatError",
    "KINDS",
    "ContextTracks",
    "InteractionSet",
    "Pair",
    "check_set_destination",
    "context_path",
    "load_set",
    "make_set",
    "meta_path",
    "write_set",
]


def load_set(csv_path: str | os.PathLike[str], context: bool = True) -> InteractionSet:
    """Load and validate a canonical CSV and its meta.json; raise DataFormatError
    naming file, row and column on the first problem.

    A v2 set's pairs get their context tracks from ``<name>.context.csv`` (checked the same
    way); ``context=False`` skips that file (every ``Pair.context`` is then None, as for a v1
    set). A v1 set loads exactly as before context existed."""
    csv_path = Path(csv_path)
    mpath = meta_path(csv_path)
    meta = load_meta(mpath)
    dt = float(meta["dt"])
    site = SiteGeometry.from_dict(meta["site"], where=f"{mpath}: site")
    entries: dict[str, dict[str, Any]] = {}
    for i, e in enumerate(meta["pairs"]):
        pid = check_pair_entry(mpath, i, e)
        if pid in entries:
            raise DataFormatError(f"{mpath}: pairs[{i}]: duplicate pair_id {pid!r}")
        entries[pid] = e

    if not csv_path.exists():
        raise DataFormatError(f"{csv_path}: file missing")
    if csv_path.is_dir():
        raise DataFormatError(f"{csv_path}: is a folder, not a CSV file")
    rows: dict[str, list[list[float]]] = {}
    order: list[str] = []
    reader = csv.reader(io.StringIO(read_text(csv_path, header_fields=True), newline=""))
    header = next(reader, None)
    if header is None:
        raise DataFormatError(f"{location(csv_path, 1)}: empty file, no header")
    header = [h.strip() for h in header]
    idx = check_header(csv_path, header)
    last_t: dict[str, float] = {}
    for line_no, rec in enumerate(reader, start=2):
        if len(rec) != len(header):
            raise DataFormatError(
                f"{location(csv_path, line_no)}: {len(rec)} fields, header has {len(header)}"
            )
        pid = rec[idx[0]].strip()
        if pid not in entries:
            raise DataFormatError(
                f"{location(csv_path, line_no, 'pair_id')}: unknown pair {pid!r} "
                f"(not listed in {mpath.name})"
            )
        if pid not in rows:
            rows[pid] = []
            order.append(pid)
        elif order[-1] != pid:
            raise DataFormatError(
                f"{location(csv_path, line_no, 'pair_id')}: rows of pair {pid!r} are not "
                "contiguous"
            )
        vals = []
        for c, j in zip(COLUMNS[1:], idx[1:], strict=True):
            where = location(csv_path, line_no, c)
            v = parse_float(rec[j], where)
            check_value(c, v, where)
            vals.append(v)
        t = vals[0]
        if pid in last_t:
            step = t - last_t[pid]
            if step <= 0:
                raise DataFormatError(
                    f"{location(csv_path, line_no, 't')}: time does not increase "
                    f"({last_t[pid]} -> {t})"
                )
            if abs(step - dt) > 1e-3 * dt + 1e-6:
                raise DataFormatError(
                    f"{location(csv_path, line_no, 't')}: time step {step:.6f} s != dt {dt}"
                )
        elif abs(t) > T0_TOL:
            raise DataFormatError(
                f"{location(csv_path, line_no, 't')}: pair {pid!r} starts at t = {t} s; t is "
                "the time since the pair's start and must start at 0 (the pair's place in "
                "its clip goes into meta.json 'time_offset_s')"
            )
        last_t[pid] = t
        rows[pid].append(vals)
    absent = [pid for pid in entries if pid not in rows]
    if absent:
        raise DataFormatError(f"{mpath}: pair(s) {absent[:5]} listed but have no rows in {csv_path}")

    arrays = {pid: np.asarray(r, dtype=float) for pid, r in rows.items()}
    contexts: dict[str, ContextTracks] = {}
    if context and meta["format_version"] == CONTEXT_FORMAT_VERSION:
        spans = {pid: PairSpan(dt, float(a[-1, 0])) for pid, a in arrays.items()}
        contexts = load_context(csv_path, mpath, meta["context"], spans)
    pairs = []
    for pid in [e["pair_id"] for e in meta["pairs"]]:
        e = dict(entries[pid])
        e.pop("pair_id")
        psite = (
            SiteGeometry.from_dict(e.pop("site"), where=f"{mpath}: pair {pid}: site")
            if "site" in e
            else site
        )
        a = arrays[pid]
        cols = {c: a[:, k + 1] for k, c in enumerate(STATE_COLUMNS)}
        pairs.append(Pair(pid, str(meta["source"]), dt, psite, a[:, 0], meta=e,
                          context=contexts.get(pid), **cols))
    return InteractionSet(
        source=str(meta["source"]), dt=dt, site=site, pairs=pairs, extra=meta.get("extra", {})
    )
