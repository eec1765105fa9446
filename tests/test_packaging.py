"""A non-editable install finds the MJCF assets inside the installed package."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_non_editable_install_ships_the_scene(tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT)],
        check=True, capture_output=True, cwd=tmp_path,
    )
    code = (
        "import pedmujoco.world.scene as s, mujoco; p = s.scene_xml_path(); "
        "m = s.CrossingScene().model; print(p); print(m.ncam)"
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=tmp_path, env=env).stdout.split()
    assert Path(out[0]).is_relative_to(target)  # from the installed copy, not the source tree
    assert out[1] == "3"
