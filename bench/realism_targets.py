"""Issue 15's realism targets, read from a study's results.json, as a markdown table.

    python bench/realism_targets.py docs/results/dut/results.json [more results.json ...]

Targets (issue 15, for the best model of the study): speed KS of the pedestrian and of the
vehicle at most 0.3, composite forward NLL at most 5, ADE at most 1.5 m, outcome agreement at
least 0.7. Every model is listed (replay and BC as references), with the sd over seeds
where the study had more than one, the bounded NLL beside the paper's, and the 3-fold
validation NLL (mean ± sd over folds). Nothing is computed but the comparison: every number
is the study's.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

TARGETS = {"KS ped_speed": ("<=", 0.3), "KS veh_speed": ("<=", 0.3), "NLL": ("<=", 5.0),
           "ADE": ("<=", 1.5), "agreement": (">=", 0.7)}


def _v(m: dict[str, Any], key: str) -> tuple[float | None, float | None]:
    if key.startswith("KS "):
        return m["features"][key[3:]]["KS"], None
    return m.get(key), m.get(f"{key}_sd")


def _meets(v: float | None, key: str) -> bool:
    op, t = TARGETS[key]
    return v is not None and (v <= t if op == "<=" else v >= t)


def _cell(v: float | None, sd: float | None, key: str | None) -> str:
    if v is None:
        return "n/a"
    s = f"{v:.2f}" + ("" if sd is None else f" ± {sd:.2f}")
    if key in TARGETS:
        s += " ✓" if _meets(v, key) else " ✗"
    return s


def table(res: dict[str, Any], name: str) -> str:
    cols = ["KS ped_speed", "KS veh_speed", "NLL", "bounded_NLL", "ADE", "FDE", "agreement"]
    folds = res.get("folds", {})
    lines = [f"### {name}", "",
             "| model | " + " | ".join(c.replace("_", " ") for c in cols) + " | 3-fold validation NLL |",
             "|---|" + "---|" * (len(cols) + 1)]
    for n, m in res["models"].items():
        cells = [_cell(*_v(m, c), c if n != "replay" else None) for c in cols]
        fm, fs = folds.get("mean", {}).get(n), folds.get("sd", {}).get(n)
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {_cell(fm, fs, None)} |")
    lines.append("")
    for label, skip in (("model", {"replay"}), ("RL variant", {"replay", "BC"})):
        cand = {n: m for n, m in res["models"].items() if n not in skip}
        if cand:
            best = min(cand, key=lambda n: (cand[n]["NLL"], n))
            met = [k for k in TARGETS if _meets(_v(cand[best], k)[0], k)]
            lines.append(f"- best {label} by NLL: **{best}**; targets met: {len(met)} of {len(TARGETS)}"
                         f" ({', '.join(met) or 'none'})")
    lines.append("- ✓/✗: target met / missed (replay unmarked)")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    for p in argv:
        path = Path(p)
        try:
            res = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            print(f"error: {path}: {e}", file=sys.stderr)
            return 2
        print(table(res, path.parent.name))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
