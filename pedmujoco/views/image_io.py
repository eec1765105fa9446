"""Frame writers: mp4, a folder of PNGs, one PNG; each appears complete or not at all."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np

from pedmujoco.tools.atomic import atomic_path


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike[str], fps: float) -> int:
    """Write frames to an mp4 (H.264 via imageio-ffmpeg); returns the frame count."""
    n = 0
    with atomic_path(path) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8,
                                ffmpeg_log_level="error") as w:
            for f in frames:
                w.append_data(f)  # type: ignore[attr-defined]  # the ffmpeg Writer
                n += 1
    return n


def write_pngs(frames: Iterable[np.ndarray], directory: str | os.PathLike[str]) -> int:
    """Write frames as ``frame_00000.png``...; the directory appears complete or not at all.

    ``directory`` must be new or empty: what a folder already holds is never deleted
    (``--frames .`` once emptied the working directory, issue 12)."""
    out = Path(directory)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".tmp_{out.name}_"))
    n = 0
    try:
        for f in frames:
            iio.imwrite(tmp / f"frame_{n:05d}.png", f)
            n += 1
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # an empty folder is replaced; one holding anything never is
        if out.exists():
            raise FileExistsError(f"{out}: exists and is not an empty folder; the frames were not "
                                  "written (nothing of it was removed)")
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return n


def write_png(img: np.ndarray, path: str | os.PathLike[str]) -> None:
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, img)
