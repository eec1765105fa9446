"""Writer of the canonical format: a set's CSV and meta.json (and, for a set with context,
its context file), rendered in memory and written as one unit, after checking that the
destination can take them.

A set without context is written as format v1, byte for byte as before context existed; a
set with context as v2: the same CSV, the context beside it, and meta.json naming the
version and the context file's hash (docs/data-format.md "Context")."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from data.canonical.context_io import context_record, render_context
from data.canonical.format import (
    COLUMNS,
    CONTEXT_FORMAT_VERSION,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAME_NOTE,
    PAIR_ID_RE,
    STATE_COLUMNS,
    InteractionSet,
    Pair,
    context_path,
    meta_path,
)
from pedmujoco.tools.atomic import atomic_write_many

_FLOAT_FMT = "{:.6f}"  # micrometres / microradians: fixed so that load -> write is byte-identical


def _csv_text(pairs: Iterable[Pair]) -> str:
    lines = [",".join(COLUMNS)]
    for p in pairs:
        if not PAIR_ID_RE.match(p.pair_id):
            raise ValueError(f"pair id {p.pair_id!r} must match {PAIR_ID_RE.pattern}")
        cols = [p.t, *(getattr(p, c) for c in STATE_COLUMNS)]
        for i in range(len(p)):
            lines.append(",".join([p.pair_id, *(_FLOAT_FMT.format(float(c[i])) for c in cols)]))
    return "\n".join(lines) + "\n"


def _meta_dict(s: InteractionSet, context: dict[str, Any] | None = None) -> dict[str, Any]:
    pairs = []
    for p in s.pairs:
        entry = {"pair_id": p.pair_id, **p.meta}
        if p.site != s.site:
            entry["site"] = p.site.to_dict()
        pairs.append(entry)
    out = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION if context is None else CONTEXT_FORMAT_VERSION,
        "source": s.source,
        "dt": s.dt,
        "frame": FRAME_NOTE,
        "site": s.site.to_dict(),
        "extra": s.extra,
        "pairs": pairs,
    }
    if context is not None:
        out["context"] = context
    return out


def check_set_destination(csv_path: str | os.PathLike[str]) -> Path:
    """Refuse, before any work, a destination where the CSV + meta.json pair cannot be
    written: a folder (``--out sub/`` or an existing folder named like the CSV), a meta
    path that is a folder, a parent that is a file, or a parent folder that is not
    writable. Raises ValueError naming the path; returns the CSV path."""
    raw = os.fspath(csv_path)
    p = Path(raw)
    if raw.endswith(("/", os.sep)) or p.is_dir():
        raise ValueError(f"{raw}: is a folder; name the CSV file to write, e.g. "
                         f"{os.path.join(raw, 'set.csv')}")
    for m, what in ((meta_path(p), "meta file"), (context_path(p), "context file")):
        if m.is_dir():
            raise ValueError(f"{m}: is a folder; the {what} of {p} cannot be written there")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent  # the nearest existing ancestor (missing folders are created)
    if not parent.is_dir():
        raise ValueError(f"{parent}: is not a folder; cannot write {p} inside it")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{parent}: folder is not writable; cannot write {p}")
    return p


def write_set(s: InteractionSet, csv_path: str | os.PathLike[str]) -> None:
    """Write ``csv_path`` and its ``.meta.json`` (and ``.context.csv`` when the pairs carry
    context) as one unit: the destination is checked first, the files are rendered in
    memory and written to temporary files, then renamed, meta.json last; a failed rename
    puts the others back (``atomic_write_many``)."""
    csv_path = check_set_destination(csv_path)
    for p in s.pairs:
        if abs(p.dt - s.dt) > 1e-12:
            raise ValueError(f"pair {p.pair_id}: dt {p.dt} != set dt {s.dt}")
    files: dict[str | os.PathLike[str], bytes] = {}
    record = None
    if s.has_context:
        files[context_path(csv_path)] = data = render_context(s.pairs)
        record = context_record(data, s.pairs)
    files[csv_path] = _csv_text(s.pairs).encode("utf-8")
    meta_text = json.dumps(_meta_dict(s, record), indent=2, sort_keys=True) + "\n"
    files[meta_path(csv_path)] = meta_text.encode("utf-8")
    atomic_write_many(files)
