"""Validation checks of a canonical CSV and its meta.json: text decoding, the meta
file's keys and pair entries, the CSV header, and each cell's number and range.

Each check raises ``DataFormatError`` naming the file, row and column of the problem,
because a silent NaN or a unit slip in real data would otherwise surface much later
as a bad fit. ``data.canonical.load.load_set`` runs them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from data.canonical.format import (
    COLUMNS,
    CONTEXT_FORMAT_VERSION,
    FORMAT_NAME,
    FORMAT_VERSIONS,
    MAX_SPEED,
    PAIR_ID_RE,
    REQUIRED_PAIR_META,
    SPEED_COLUMNS,
    DataFormatError,
)

TWO_PI = 2.0 * math.pi
ANGLE_TOL = 1e-5  # rad: the writer rounds to 1e-6, so a wrapped 2*pi may print as 6.283185
T0_TOL = 1e-6  # s


def location(path: Path | str, row: int | None = None, column: str | None = None) -> str:
    """``path: row R, column 'c'`` for an error message (row and column optional)."""
    s = str(path)
    if row is not None:
        s += f": row {row}"
    if column is not None:
        s += f", column {column!r}"
    return s


def is_number(v: Any) -> bool:
    """A JSON number: ``true``/``false`` are not numbers (Python counts bool as int)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def read_text(path: Path, header_fields: bool = False) -> str:
    """The file's text, UTF-8 with or without a byte-order mark (spreadsheet programs
    write "CSV UTF-8" with one). A byte that is not UTF-8 is an error naming the row
    and, for a CSV, the column it sits in."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        row = data.count(b"\n", 0, e.start) + 1
        line_start = data.rfind(b"\n", 0, e.start) + 1
        where = f"{path}: row {row}"
        if header_fields and row > 1:
            header = data[: data.find(b"\n")].decode("utf-8-sig", "replace").strip().split(",")
            k = data.count(b",", line_start, e.start)
            if k < len(header):
                where += f", column {header[k].strip()!r}"
        raise DataFormatError(
            f"{where}: byte 0x{data[e.start]:02x} is not UTF-8 (save the file as UTF-8)"
        ) from None


def load_meta(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise DataFormatError(f"{path}: meta file missing (it must sit beside the CSV)")
    try:
        meta = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise DataFormatError(f"{path}: row {e.lineno}, column {e.colno}: bad JSON: {e.msg}") from e
    if not isinstance(meta, dict):
        raise DataFormatError(f"{path}: must hold a JSON object, got {type(meta).__name__}")
    for key in ("format", "format_version", "source", "dt", "site", "pairs"):
        if key not in meta:
            raise DataFormatError(f"{path}: missing key {key!r}")
    if (meta["format"] != FORMAT_NAME or not is_number(meta["format_version"])
            or meta["format_version"] not in FORMAT_VERSIONS):
        raise DataFormatError(
            f"{path}: format {meta['format']!r} v{meta['format_version']!r}, expected "
            f"{FORMAT_NAME!r} v{' or v'.join(map(str, FORMAT_VERSIONS))}"
        )
    if (meta["format_version"] == CONTEXT_FORMAT_VERSION) != ("context" in meta):
        raise DataFormatError(
            f"{path}: format v{meta['format_version']} with{'out' if 'context' not in meta else ''} "
            f"key 'context': a v{CONTEXT_FORMAT_VERSION} set (and only it) names its context file")
    dt = meta["dt"]
    if not (is_number(dt) and math.isfinite(dt) and dt > 0):
        raise DataFormatError(f"{path}: key 'dt' must be a positive number (s), got {dt!r}")
    if not isinstance(meta["site"], dict):
        raise DataFormatError(f"{path}: key 'site' must be an object, got {meta['site']!r}")
    pairs = meta["pairs"]
    if not isinstance(pairs, list) or not all(isinstance(e, dict) for e in pairs):
        raise DataFormatError(
            f"{path}: key 'pairs' must be a list of objects (one per pair), got "
            f"{json.dumps(pairs)[:80]}"
        )
    return meta


def check_pair_entry(mpath: Path, i: int, e: dict[str, Any]) -> str:
    """Validate one ``pairs[i]`` entry of meta.json; return its pair id."""
    pid = e.get("pair_id")
    if not isinstance(pid, str) or not PAIR_ID_RE.match(pid):
        raise DataFormatError(f"{mpath}: pairs[{i}]: bad pair_id {pid!r}")
    missing = [k for k in REQUIRED_PAIR_META if k not in e]
    if missing:
        raise DataFormatError(f"{mpath}: pairs[{i}] ({pid}): missing key(s) {missing}")
    off = e["time_offset_s"]
    if not (is_number(off) and math.isfinite(off)):
        raise DataFormatError(f"{mpath}: pairs[{i}] ({pid}): 'time_offset_s' must be a number "
                              f"(s), got {off!r}")
    n = e["n_others_within_10m"]
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        raise DataFormatError(f"{mpath}: pairs[{i}] ({pid}): 'n_others_within_10m' must be a "
                              f"count >= 0, got {n!r}")
    return pid


def check_header(csv_path: Path, header: list[str],
                 columns: tuple[str, ...] = COLUMNS) -> list[int]:
    """Indices of ``columns`` (the main CSV's by default) in ``header``; a missing or a
    duplicated column is an error."""
    seen: set[str] = set()
    for h in header:
        if h in seen:
            raise DataFormatError(f"{location(csv_path, 1, h)}: duplicated column")
        seen.add(h)
    for c in columns:
        if c not in seen:
            raise DataFormatError(f"{location(csv_path, 1, c)}: missing column")
    return [header.index(c) for c in columns]


def check_value(c: str, v: float, where: str) -> None:
    """Range of one cell (docs/data-format.md, "Frame and conventions")."""
    if c in SPEED_COLUMNS and not (0.0 <= v <= MAX_SPEED):
        raise DataFormatError(f"{where}: speed {v} outside [0, {MAX_SPEED}] m/s")
    if c == "veh_heading" and not (-ANGLE_TOL <= v <= TWO_PI + ANGLE_TOL):
        raise DataFormatError(f"{where}: heading {v} rad outside [0, 2*pi) (math convention, "
                              "wrapped; a straight approach is pi)")
    if c == "ped_heading" and not (abs(v) <= math.pi + ANGLE_TOL):
        raise DataFormatError(f"{where}: heading {v} rad outside [-pi, pi] (from +y)")


def parse_float(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DataFormatError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise DataFormatError(f"{where}: value {text!r} is not finite")
    return v
