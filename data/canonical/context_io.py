"""The context file of a v2 set (``<name>.context.csv``): rendered for the writer, parsed and
checked for the loader, and its record in meta.json (rows, tracks, sha256).

Why vectorised: the DUT set's context has about a quarter of a million rows, 40 times its
pairs' rows, so the cell-by-cell parse of the main CSV would dominate loading. The whole file
is parsed by ``numpy.loadtxt`` and checked column by column; only when that fails is the file
read again row by row, to name the first bad row and column as every check of the format does.
The sha256 recorded in meta.json ties the file to its set: anything that hashes meta.json (the
study's input check) then covers the context too.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from data.canonical.checks import (
    ANGLE_TOL,
    check_header,
    is_number,
    location,
    parse_float,
    read_text,
)
from data.canonical.context import CONTEXT_COLUMNS, CONTEXT_VALUE_COLUMNS, KINDS, ContextTracks
from data.canonical.format import MAX_SPEED, DataFormatError, Pair, context_path

_GRID_TOL = 1e-4  # in steps: the writer rounds t to 1e-6 s, a thousandth of a 0.1 s step


class PairSpan(NamedTuple):
    """What the context of one pair is checked against."""

    dt: float  # s
    duration: float  # s, the pair's last t


# --------------------------------------------------------------------------- writing


def render_context(pairs: Sequence[Pair]) -> bytes:
    """The context file of ``pairs`` (each with a context), 6 decimals like the main CSV."""
    lines = [",".join(CONTEXT_COLUMNS)]
    for p in pairs:
        c = p.context
        if c is None:
            raise ValueError(f"pair {p.pair_id}: no context in a set whose pairs carry context "
                             "(give it ContextTracks.empty() if its clip holds nobody else)")
        kinds = np.asarray(KINDS)[c.kind].tolist()
        for tid, k, t, x, y, sp, h in zip(c.track_id.tolist(), kinds, c.t.tolist(), c.x.tolist(),
                                          c.y.tolist(), c.speed.tolist(), c.heading.tolist(),
                                          strict=True):
            lines.append(f"{p.pair_id},{tid},{k},{t:.6f},{x:.6f},{y:.6f},{sp:.6f},{h:.6f}")
    return ("\n".join(lines) + "\n").encode("utf-8")


def context_record(data: bytes, pairs: Sequence[Pair]) -> dict[str, Any]:
    """meta.json's ``context`` entry: what the file holds and its hash."""
    tracks = sum(p.context.n_tracks for p in pairs if p.context is not None)
    return {"rows": data.count(b"\n") - 1, "tracks": tracks,
            "sha256": hashlib.sha256(data).hexdigest()}


# --------------------------------------------------------------------------- loading


_RECORD_KEYS = ("rows", "tracks", "sha256")


def _check_record(mpath: Path, rec: Any) -> dict[str, Any]:
    """meta.json's ``context``: the file's sha256 (required), its rows and tracks (counts,
    optional for a hand-made set; checked against the file when present)."""
    if not isinstance(rec, dict) or not isinstance(rec.get("sha256"), str):
        raise DataFormatError(f"{mpath}: key 'context' must be an object with a 'sha256' "
                              f"string (a v2 set names its context file's hash), got {rec!r}")
    unknown = sorted(set(rec) - set(_RECORD_KEYS))
    if unknown:
        raise DataFormatError(f"{mpath}: key 'context': unknown key(s) {unknown}; "
                              f"known: {list(_RECORD_KEYS)}")
    for key in ("rows", "tracks"):
        v = rec.get(key, 0)
        if not (is_number(v) and isinstance(v, int) and v >= 0):
            raise DataFormatError(f"{mpath}: key 'context': {key!r} must be a count (an "
                                  f"integer >= 0), got {v!r}")
    return rec


def _check_counts(path: Path, mpath: Path, rec: dict[str, Any], rows: int, tracks: int) -> None:
    for key, n in (("rows", rows), ("tracks", tracks)):
        if key in rec and rec[key] != n:
            raise DataFormatError(f"{mpath}: key 'context': {key!r} says {rec[key]}, but "
                                  f"{path.name} holds {n}")


def _raw_cell(text: str, header: list[str], row: int, column: str) -> str:
    """The text of one cell (file row ``row``, header = 1), for an error message."""
    line = text.split("\n", row)[row - 1]
    return next(csv.reader([line]))[header.index(column)]


def _row_by_row(path: Path, text: str, header: list[str]) -> None:
    """Find and name the first row the fast parse refused (a slow path: errors only)."""
    reader = csv.reader(io.StringIO(text, newline=""))
    next(reader)
    idx = {c: header.index(c) for c in CONTEXT_COLUMNS}
    for line_no, rec in enumerate(reader, start=2):
        if len(rec) != len(header):
            raise DataFormatError(f"{location(path, line_no)}: {len(rec)} fields, header has "
                                  f"{len(header)}")
        tid = rec[idx["track_id"]].strip()
        if not tid.lstrip("-").isdigit():
            raise DataFormatError(f"{location(path, line_no, 'track_id')}: not an integer: "
                                  f"{tid!r}")
        for c in CONTEXT_VALUE_COLUMNS:
            parse_float(rec[idx[c]], location(path, line_no, c))


def _parse(path: Path, text: str, header: list[str], max_id_len: int) -> np.ndarray:
    cols = check_header(path, header, CONTEXT_COLUMNS)
    n_lines = text.count("\n") + (not text.endswith("\n"))  # the header included
    if text.count(",") != n_lines * (len(header) - 1):
        _row_by_row(path, text, header)  # a row with another number of fields
    dtype = np.dtype([("pair_id", f"U{max_id_len + 1}"), ("track_id", "i8"), ("kind", "U4"),
                      *((c, "f8") for c in CONTEXT_VALUE_COLUMNS)])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            # from the file, not from ``text``: numpy reads it in chunks, where a StringIO of
            # the text would hold a second, 4-byte-per-character copy (60 MiB for DUT)
            # (comments=None: a row starting with "#" is a bad row, not a skipped one)
            return np.loadtxt(path, dtype=dtype, delimiter=",", skiprows=1, usecols=cols,
                              ndmin=1, encoding="utf-8-sig", comments=None)
    except ValueError as e:
        _row_by_row(path, text, header)
        raise DataFormatError(f"{path}: cannot parse ({e})") from None


def _first_bad(path: Path, bad: np.ndarray, column: str, what: str, values: np.ndarray,
               row0: int = 0) -> None:
    """Raise naming the first row where ``bad`` holds, if any. ``bad[i]`` is data row
    ``row0 + i``, which is file row ``row0 + i + 2`` (the header is row 1)."""
    hits = np.flatnonzero(bad)
    if len(hits):
        i = int(hits[0])
        raise DataFormatError(f"{location(path, row0 + i + 2, column)}: {what} "
                              f"(got {values[i].item()!r})")


def _check_cells(path: Path, text: str, header: list[str], a: np.ndarray) -> None:
    for c in CONTEXT_VALUE_COLUMNS:
        _first_bad(path, ~np.isfinite(a[c]), c, "value is not finite", a[c])
    bad = np.flatnonzero(~np.isin(a["kind"], KINDS))
    if len(bad):  # the parsed kind is cut to 4 characters: name the cell as written
        row = int(bad[0]) + 2
        raise DataFormatError(f"{location(path, row, 'kind')}: kind must be one of {KINDS} "
                              f"(got {_raw_cell(text, header, row, 'kind')!r})")
    sp = a["speed"]
    _first_bad(path, (sp < 0) | (sp > MAX_SPEED), "speed",
               f"speed outside [0, {MAX_SPEED}] m/s", sp)
    h = a["heading"]
    _first_bad(path, (h < -ANGLE_TOL) | (h > 2 * math.pi + ANGLE_TOL), "heading",
               "heading outside [0, 2*pi) rad (math convention: from +x, counter-clockwise)", h)


def _check_pair_rows(path: Path, a: np.ndarray, row0: int, pid: str, span: PairSpan) -> None:
    """One pair's rows (``a``, from data row ``row0``): on its time grid, in its span, each
    track's rows contiguous with time increasing."""
    t = a["t"]
    steps = t / span.dt
    where = f"pair {pid!r}: "
    _first_bad(path, np.abs(steps - np.round(steps)) > _GRID_TOL, "t",
               where + f"time not on the pair's grid of {span.dt} s", t, row0)
    _first_bad(path, (t < -1e-6) | (t > span.duration + 1e-6), "t",
               where + f"time outside the pair's span 0..{span.duration:.6f} s", t, row0)
    same = (a["track_id"][1:] == a["track_id"][:-1]) & (a["kind"][1:] == a["kind"][:-1])
    _first_bad(path, same & (np.diff(t) <= 0), "t", where + "time does not increase within a "
               "track", t[1:], row0 + 1)
    starts = np.r_[0, np.flatnonzero(~same) + 1] if len(a) else np.zeros(0, int)
    keys = list(zip(a["kind"][starts].tolist(), a["track_id"][starts].tolist(), strict=True))
    if len(set(keys)) != len(keys):
        seen: set[tuple[str, int]] = set()
        for s, k in zip(starts, keys, strict=True):
            if k in seen:
                raise DataFormatError(f"{location(path, row0 + int(s) + 2, 'track_id')}: {where}"
                                      f"rows of track {k[0]} {k[1]} are not contiguous")
            seen.add(k)


def _kind_codes(kind: np.ndarray) -> np.ndarray:
    codes = np.zeros(len(kind), np.int8)
    for i, k in enumerate(KINDS):
        codes[kind == k] = i
    return codes


def load_context(csv_path: Path, mpath: Path, record: Any,
                 spans: Mapping[str, PairSpan]) -> dict[str, ContextTracks]:
    """The context of every pair of a v2 set, checked; views of one array per column."""
    path = context_path(csv_path)
    rec = _check_record(mpath, record)
    if not path.is_file():
        raise DataFormatError(f"{path}: context file missing (meta.json {mpath.name} is "
                              "format v2: its pairs carry context tracks in this file)")
    if hashlib.sha256(path.read_bytes()).hexdigest() != rec["sha256"]:
        raise DataFormatError(f"{path}: sha256 differs from the one in {mpath.name}: the file was "
                              "changed or belongs to another set (re-extract the set)")
    text = read_text(path, header_fields=True)
    header = [h.strip() for h in text[: text.find("\n")].split(",")] if text else []
    if not text or header == [""]:
        raise DataFormatError(f"{location(path, 1)}: empty file, no header")
    a = _parse(path, text, header, max(map(len, spans), default=1))
    _check_cells(path, text, header, a)
    pid = a["pair_id"]
    runs = np.r_[0, np.flatnonzero(pid[1:] != pid[:-1]) + 1] if len(a) else np.zeros(0, int)
    cols = ContextTracks(np.ascontiguousarray(a["track_id"]), _kind_codes(a["kind"]),
                         *(np.ascontiguousarray(a[c]) for c in CONTEXT_VALUE_COLUMNS))
    out: dict[str, ContextTracks] = {}
    for lo, hi in zip(runs, np.r_[runs[1:], len(a)], strict=True):
        p = str(pid[lo])
        if p not in spans:
            raise DataFormatError(f"{location(path, int(lo) + 2, 'pair_id')}: unknown pair {p!r} "
                                  f"(not listed in {mpath.name})")
        if p in out:
            raise DataFormatError(f"{location(path, int(lo) + 2, 'pair_id')}: rows of pair {p!r} "
                                  "are not contiguous")
        _check_pair_rows(path, a[lo:hi], int(lo), p, spans[p])
        out[p] = cols.rows(slice(int(lo), int(hi)))
    _check_counts(path, mpath, rec, len(a), sum(c.n_tracks for c in out.values()))
    return {p: out.get(p, ContextTracks.empty()) for p in spans}
