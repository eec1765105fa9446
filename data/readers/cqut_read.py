"""Parsing of the upstream CQUT-PVI layout and validation of its cells: where the
event files are, and each file read into raw events.

The layout (``CP1.txt``, ``CP2.txt``, ``NCP1.txt``, ``NCP2.txt``, ``*_v2.txt``):
tab-separated, no header, 16 cells per row (the last 3 empty), no time column. A
break in the structure (cell count, integer event ids, contiguous events) raises
``DataFormatError`` naming file, row and column, because the file is not in this
layout at all; a defective *value* in a cell the reader uses (empty, ``#DIV/0!``,
inf, a speed above 60 m/s, a negative speed) marks that event's ``defect`` only,
because the upstream files hold such cells and the other events are good.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from data.canonical.load import MAX_SPEED, DataFormatError
from data.readers.sources import CQUT

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_ROOT = PROJECT_ROOT / ".." / "shared" / "data" / "cqut"
ENV_VAR = CQUT.env_var  # "PEDMUJOCO_CQUT"
FILE_GLOB = "*.txt"
N_CELLS = 13  # cells holding data; any further cells must be empty
COLUMNS = (
    "event", "ped_x", "ped_y", "ped_speed", "ped_accel", "ped_wait",
    "veh_x", "veh_y", "veh_speed", "veh_accel", "veh_wait", "distance", "pet",
)
USED_COLUMNS = ("ped_x", "ped_y", "ped_speed", "veh_x", "veh_y", "veh_speed")
SPEED_COLUMNS = ("ped_speed", "veh_speed")


def resolve_root(root: str | os.PathLike[str] | None = None) -> Path:
    """``root`` if given, else ``$PEDMUJOCO_CQUT``, else ``../shared/data/cqut``.
    ``root`` may be this folder or the upstream ``CQUT-PVI/`` folder (any ``*.txt``)."""
    given = root is not None or bool(os.environ.get(ENV_VAR))
    if root is None:
        root = os.environ.get(ENV_VAR) or DEFAULT_ROOT
    p = Path(root)
    if not p.is_dir() or not data_files(p):
        raise FileNotFoundError(CQUT.missing_message(p, given, f"{FILE_GLOB} event files"))
    return p.resolve()


def data_files(root: Path) -> list[Path]:
    """The event files of a CQUT folder (README and licence excluded). Where both
    ``X.txt`` and ``X_v2.txt`` exist only ``X_v2.txt`` is read: the upstream
    repository's revision of the same recording, which would otherwise count its
    events twice (see ``superseded_files``)."""
    files = sorted(f for f in root.glob(FILE_GLOB)
                   if f.is_file() and f.name.upper() not in ("README.TXT", "LICENSE.TXT"))
    gone = set(superseded_files(files))
    return [f for f in files if f not in gone]


def superseded_files(files: Sequence[Path]) -> list[Path]:
    """``X.txt`` of every ``X_v2.txt`` present."""
    names = {f.name.lower() for f in files}
    return [f for f in files if f"{f.stem.lower()}_v2{f.suffix.lower()}" in names]


# --------------------------------------------------------------------------- raw reading


class RawEvent(NamedTuple):
    """One event's rows as read: columns ``COLUMNS[1:]`` (NaN where a cell is bad)."""

    file: str
    event: int
    first_row: int  # 1-based line number of the event's first row
    cells: dict[str, np.ndarray]
    defect: tuple[str, str] | None  # (drop reason, "file: row R, column 'c': ...") or None


def _cell(text: str) -> float:
    """A cell's value; NaN for an empty cell, a spreadsheet error or any non-number."""
    try:
        return float(text)
    except ValueError:
        return math.nan


UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")


def read_text(path: Path) -> str:
    """The file's text: UTF-8, with or without a byte-order mark. Anything else is a
    DataFormatError naming the file, the row and (for a bad byte) the column.

    Why: a spreadsheet's "Unicode text" export is UTF-16; its byte-order mark used to give a
    bare UnicodeDecodeError naming no file, and without one its NUL bytes decode as UTF-8 and
    gave "cell beyond the 13 data cells is not empty: '\\x00'"."""
    data = path.read_bytes()
    nul = data.find(b"\x00")
    if data.startswith(UTF16_BOMS) or nul >= 0:
        bom = data.startswith(UTF16_BOMS)
        row = 1 if bom else data.count(b"\n", 0, nul) + 1
        raise DataFormatError(f"{path}: row {row}: {'a UTF-16 byte-order mark' if bom else 'a NUL byte'}: "
                              "not UTF-8 text (UTF-16, as a spreadsheet's 'Unicode text' export "
                              "writes?); save it as UTF-8")
    body = data[3:] if data.startswith(b"\xef\xbb\xbf") else data
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError as e:
        row = body.count(b"\n", 0, e.start) + 1
        k = body.count(b"\t", body.rfind(b"\n", 0, e.start) + 1, e.start)  # cells before the byte
        column = repr(COLUMNS[k]) if k < len(COLUMNS) else str(k)
        raise DataFormatError(f"{path}: row {row}, column {column}: byte 0x{body[e.start]:02x} is "
                              "not UTF-8 (save the file as UTF-8)") from None


def read_file(path: Path) -> list[RawEvent]:
    """All events of one CQUT file. Structural problems raise DataFormatError
    (file, row, column); bad values in used cells mark the event's ``defect``."""
    name = str(path)
    rows: dict[int, list[list[float]]] = {}
    first_row: dict[int, int] = {}
    defect: dict[int, tuple[str, str]] = {}
    last: int | None = None
    with io.StringIO(read_text(path), newline="") as f:  # lines split as open(newline="") does
        for row_no, line in enumerate(f, start=1):
            line = line.rstrip("\r\n")
            if not line.strip():
                continue
            rec = line.split("\t")
            if len(rec) < N_CELLS:
                raise DataFormatError(
                    f"{name}: row {row_no}: {len(rec)} cells, expected {N_CELLS} (16 with the "
                    "empty tail)"
                )
            extra = [i for i, c in enumerate(rec[N_CELLS:], start=N_CELLS) if c.strip()]
            if extra:
                raise DataFormatError(
                    f"{name}: row {row_no}, column {extra[0]}: cell beyond the {N_CELLS} data "
                    f"cells is not empty: {rec[extra[0]]!r}"
                )
            try:
                ev = int(float(rec[0]))
            except (ValueError, OverflowError):  # OverflowError: "inf"
                raise DataFormatError(
                    f"{name}: row {row_no}, column 'event': not an event id: {rec[0]!r}"
                ) from None
            if ev != float(rec[0]):
                raise DataFormatError(
                    f"{name}: row {row_no}, column 'event': not an integer: {rec[0]!r}"
                )
            if ev != last:
                if ev in rows:
                    raise DataFormatError(
                        f"{name}: row {row_no}, column 'event': rows of event {ev} are not "
                        "contiguous"
                    )
                rows[ev], first_row[ev] = [], row_no
                last = ev
            vals = [_cell(c) for c in rec[1:N_CELLS]]
            if ev not in defect:
                for c, text, v in zip(COLUMNS[1:], rec[1:N_CELLS], vals, strict=True):
                    if c not in USED_COLUMNS:
                        continue
                    where = f"{name}: row {row_no}, column {c!r}"
                    if not math.isfinite(v):
                        defect[ev] = ("bad_cell", f"{where}: not a finite number: {text!r}")
                        break
                    if c in SPEED_COLUMNS and v > MAX_SPEED:
                        defect[ev] = ("speed_above_60", f"{where}: speed {v} m/s > {MAX_SPEED}")
                        break
                    if c in SPEED_COLUMNS and v < 0:
                        defect[ev] = ("bad_cell", f"{where}: negative speed {v}")
                        break
            rows[ev].append(vals)
    if not rows:
        raise DataFormatError(f"{name}: no rows")
    out = []
    for ev, r in rows.items():
        a = np.asarray(r, dtype=float)
        cells = {c: a[:, i] for i, c in enumerate(COLUMNS[1:])}
        out.append(RawEvent(name, ev, first_row[ev], cells, defect.get(ev)))
    return out
