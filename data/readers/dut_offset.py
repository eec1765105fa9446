"""The offset of a DUT clip against the reference clip: the drone frame moves by up to
~2 m between clips, so positions are shifted into the reference clip's frame.

Why its own module: an annotated offset (``dut_site.txt``) is used as it is; a clip
without one is estimated from its background image against the reference clip's zebra,
which needs the image stack (matplotlib's image reader, scipy's ndimage and signal),
imported inside ``estimate_offset`` so that reading annotated clips does not load it.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from data.readers.dut_frame import DutSite, load_site
from data.readers.dut_read import clip_files

MIN_OFFSET_NCC = 0.5  # an estimated clip offset needs this correlation (annotated: 0.67-1.0)


class OffsetEstimatedWarning(UserWarning):
    """A clip had no annotated offset; the background estimate is used instead."""


def clip_offset(root: Path, clip: int, site: DutSite
                ) -> tuple[tuple[float, float], dict[str, Any]]:
    """The clip's offset (m) against the reference clip, and what to record in its
    pairs' metadata. Annotated offsets (``dut_site.txt``) are used as they are; a clip
    without one (the public clips 14-17) gets ``estimate_offset()`` with a warning,
    and its pairs carry ``offset_estimated_m = [dx, dy]`` and ``offset_ncc``. An
    estimate whose correlation is below MIN_OFFSET_NCC is refused: annotate the clip."""
    off = site.offsets.get(clip)
    if off is not None:
        return off, {}
    files = clip_files(root, clip)
    for key in ("ratio", "background"):
        if not files[key].exists():
            raise ValueError(f"{site.path}: no offset_{clip:02d} for clip {clip}, and it cannot "
                             f"be estimated: {files[key]} missing")
    dx, dy, ncc = estimate_offset(root, clip, site)
    if ncc < MIN_OFFSET_NCC:
        raise ValueError(f"{site.path}: no offset_{clip:02d} for clip {clip}, and the estimate "
                         f"({dx:.2f}, {dy:.2f}) m matches the reference zebra poorly (ncc "
                         f"{ncc:.2f} < {MIN_OFFSET_NCC}): annotate offset_{clip:02d}")
    warnings.warn(f"{site.path}: no offset_{clip:02d} for clip {clip}; using the offset "
                  f"estimated from its background: {dx:.2f} {dy:.2f} m (ncc {ncc:.2f}); it "
                  "is recorded in the pairs' metadata as 'offset_estimated_m'",
                  OffsetEstimatedWarning, stacklevel=3)
    return (dx, dy), {"offset_estimated_m": [round(dx, 3), round(dy, 3)],
                      "offset_ncc": round(ncc, 3)}


def estimate_offset(root: Path, clip: int, site: DutSite | None = None, res: float = 0.05
                    ) -> tuple[float, float, float]:
    """Step 2 of dut_site.txt: the clip's shift against the reference clip's zebra
    (normalised cross-correlation of high-passed backgrounds). Returns (dx, dy, ncc)."""
    import matplotlib.pyplot as plt  # deferred: only the offset estimate reads images
    from scipy import ndimage, signal

    site = site or load_site()

    def load(n: int) -> np.ndarray:
        f = clip_files(root, n)
        ratio = float(f["ratio"].read_text().split()[0])
        im = plt.imread(f["background"])[..., :3].mean(-1)
        h, w = im.shape
        ys, xs = np.mgrid[0 : h / ratio : res, 0 : w / ratio : res]
        g = ndimage.map_coordinates(im, [ys * ratio, xs * ratio], order=1)
        return g - ndimage.gaussian_filter(g, 0.5 / res)

    x0, x1, y0, y1 = 10.0, 20.0, 5.5, 13.5
    ref = load(site.reference_clip)
    tpl = ref[int(y0 / res) : int(y1 / res), int(x0 / res) : int(x1 / res)]
    tpl = (tpl - tpl.mean()) / tpl.std()
    img = load(clip)
    ones = np.ones_like(tpl)
    num = signal.fftconvolve(img, tpl[::-1, ::-1], mode="valid")
    s1 = signal.fftconvolve(img, ones, mode="valid")
    s2 = signal.fftconvolve(img**2, ones, mode="valid")
    sd = np.sqrt(np.maximum(s2 / tpl.size - (s1 / tpl.size) ** 2, 1e-12))
    ncc = num / (tpl.size * sd)
    i, j = np.unravel_index(int(ncc.argmax()), ncc.shape)
    return float(j * res - x0), float(i * res - y0), float(ncc.max())
