"""How ``fitting.study.publish`` writes a destination, once every check passed: whole into
``DEST.partial`` (marker first), then renamed into place with the old one aside as
``DEST.old``, so a crash leaves the old or the new, never half; figures re-encoded smaller
above a size; the models' README.md with the commands that load them.

Why a module of its own: what is written, and in which order, is the part a crash must
not be able to leave half done; the checks (``fitting.study.publish_checks``) never write.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fitting.study.publish_checks import MARKER, README_MARK, PublishError, marker_doc


def shrink_png(src: Path, dest: Path, max_bytes: int) -> None:
    """Copy a PNG, re-encoded smaller when it is over ``max_bytes``: first as a 256-colour
    palette image (plots use few colours), then at half size until it fits or is 600 px
    wide. Why: dense trajectory plots are 1-2 MB as matplotlib
    writes them, and the repository keeps every published figure."""
    from PIL import Image  # matplotlib's own image dependency; only when publishing

    if src.stat().st_size <= max_bytes:
        shutil.copy2(src, dest)
        return
    try:
        with Image.open(src) as im:
            img = im.convert("RGB")
    except (OSError, ValueError) as e:  # UnidentifiedImageError is an OSError
        raise PublishError(f"{src}: not a readable PNG ({e}); nothing was published") from None
    while True:
        img.quantize(256).save(dest, format="PNG", optimize=True)
        if dest.stat().st_size <= max_bytes or img.width <= 600:
            return
        img = img.resize((img.width // 2, img.height // 2), Image.Resampling.LANCZOS)


def models_readme(study: dict[str, Any], entries: list[tuple[str, str, int, str]],
                   files: Sequence[str]) -> str:
    st = study.get("settings", {})
    data = Path(str(st.get("data", "DATA.csv"))).name
    lines = [f"# Models of the `{st.get('profile', '?')}` study on `{data}`", "",
             "Copied from the study's finished tasks by `python -m fitting.study_publish`; the "
             "report made from them is in the matching `docs/results/` folder.", "",
             "| folder | model | seed | from task |", "|---|---|---|---|"]
    lines += [f"| `{d}` | {m} | {s} | `{t}` |" for d, m, s, t in entries]
    variants = [d for d, m, _, _ in entries if m != "BC"]
    first_v = "VMC" if "VMC" in variants else next(iter(variants), None)
    lines += ["", "Each variant folder is a `training.sac.run` run (SB3 policies without replay "
              "buffers, `config.json` with the whole simulation config) plus the all-pairs fit's "
              "`result.json` (its best population) and `fit.json` (every BO evaluation). Load one:", "",
              "```", f"python -m fitting.evaluate --data {data} --model human=replay \\"]
    if first_v:
        lines += [f"    --model {first_v}={{this folder}}/{first_v} "
                  f"--fit {first_v}={{this folder}}/{first_v}/result.json \\"]
    lines += ["    --model BC={this folder}/BC --out OUT", "```", "",
              f"Settings of the study (from study.json): seeds {st.get('seeds')}, folds {st.get('folds')}, "
              f"BO {st.get('iters')} evaluations ({st.get('initial')} random), {st.get('repeats')} rollouts "
              f"per segment, training {json.dumps(st.get('train'))}.", "",
              "The line below marks this folder as written by `fitting.study_publish` (what `--replace` "
              "may replace).", "", README_MARK + json.dumps(marker_doc("models", files)) + " -->", ""]
    return "\n".join(lines)


def write_partial(dest: Path, kind: str, files: dict[str, Path], max_bytes: int, readme: str = "") -> Path:
    """``DEST.partial`` written whole, its marker first (so that a crash leaves a folder
    the next publish knows it may remove); a stale one was checked to be publish's own."""
    partial = dest.with_name(dest.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    if kind == "report":
        marker = json.dumps(marker_doc(kind, [MARKER, *files]), indent=1)
        (partial / MARKER).write_text(marker + "\n", encoding="utf-8")
    else:
        (partial / "README.md").write_text(readme, encoding="utf-8")
    for rel, src in files.items():
        (partial / rel).parent.mkdir(parents=True, exist_ok=True)
        if rel.startswith("figures/"):
            shrink_png(src, partial / rel, max_bytes)
        else:
            shutil.copy2(src, partial / rel)
    return partial


def swap_into_place(partial: Path, dest: Path) -> None:
    """``partial`` becomes ``dest``; an old ``dest`` is renamed aside, then removed (an old
    ``DEST.old`` was checked to be publish's own)."""
    old = dest.with_name(dest.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if dest.exists():
        os.replace(dest, old)
    os.replace(partial, dest)
    shutil.rmtree(old, ignore_errors=True)
