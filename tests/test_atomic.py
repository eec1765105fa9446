"""Atomic writes leave the old file or the new one, never a partial one."""

from __future__ import annotations

from pathlib import Path

import pytest

from pedmujoco.tools.atomic import atomic_path, atomic_write_json, atomic_write_text


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    atomic_write_json(out, {"nll": 1.0})
    with pytest.raises(RuntimeError):
        with atomic_path(out) as tmp:
            tmp.write_text('{"nll": 2')  # half written, then the run dies
            raise RuntimeError("killed")
    assert out.read_text() == '{\n  "nll": 1.0\n}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


def test_successful_write_replaces_and_keeps_the_suffix(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "fig.png"
    with atomic_path(out) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == out.parent
        tmp.write_bytes(b"new")
    assert out.read_bytes() == b"new"
    atomic_write_text(out, "newer")
    assert out.read_text() == "newer"
