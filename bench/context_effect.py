"""What the crowd changes (issue 31, deliverable 5): two studies' results.json, per feature.

    python bench/context_effect.py WITH_CONTEXT/results.json WITHOUT_CONTEXT/results.json

For the best RL variant of each study (lowest composite forward NLL, replay and BC left out)
and for every model the two studies share: each feature's two-sample KS and forward NLL with
and without context, the composite NLL and ADE, and the share of rollouts in which the
vehicle hit a replayed road user. Then issue 31's must-hold on the published DUT study with
context: the best RL variant's vehicle speed KS at most 0.3, and its ``veh_accel`` forward
NLL at most half of the best variant's without context. Nothing is computed but the
comparison: every number is the studies'.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

VEH_SPEED_KS_MAX = 0.3
VEH_ACCEL_NLL_RATIO_MAX = 0.5
_NOT_RL = ("replay", "BC")


def best_rl(res: dict[str, Any]) -> str:
    """The RL model of a study with the lowest composite forward NLL (ties: by name)."""
    cand = {n: m for n, m in res["models"].items() if n not in _NOT_RL}
    if not cand:
        raise ValueError("the study has no RL model (only replay and BC)")
    return min(cand, key=lambda n: (cand[n]["NLL"], n))


def _f(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def feature_table(a: dict[str, Any], b: dict[str, Any], name_a: str, name_b: str) -> list[str]:
    """Markdown rows: each feature's KS and forward NLL of model ``a`` (with) and ``b`` (without)."""
    lines = [f"| feature | KS {name_a} | KS {name_b} | NLL {name_a} | NLL {name_b} |",
             "|---|---|---|---|---|"]
    for feat in sorted(set(a["features"]) | set(b["features"])):
        fa, fb = a["features"].get(feat, {}), b["features"].get(feat, {})
        lines.append(f"| {feat} | {_f(fa.get('KS'))} | {_f(fb.get('KS'))} | {_f(fa.get('NLL'))} | "
                     f"{_f(fb.get('NLL'))} |")
    for key in ("NLL", "ADE", "agreement"):
        lines.append(f"| **{key}** | | | {_f(a.get(key))} | {_f(b.get(key))} |")
    share = a.get("details", {}).get("context_collision_share")
    if share is not None:
        lines.append(f"| context collisions (share of rollouts) | | | {_f(share)} | |")
    return lines


def must_hold(with_ctx: dict[str, Any], without: dict[str, Any]) -> tuple[list[str], bool]:
    """Issue 31's two figures on the best RL variants, and whether both hold."""
    bw, bo = best_rl(with_ctx), best_rl(without)
    ks = with_ctx["models"][bw]["features"]["veh_speed"]["KS"]
    nll_w = with_ctx["models"][bw]["features"]["veh_accel"]["NLL"]
    nll_o = without["models"][bo]["features"]["veh_accel"]["NLL"]
    ks_ok = ks <= VEH_SPEED_KS_MAX
    # "at most half": for positive NLLs; a lower (negative) NLL is better in every case.
    ratio_ok = nll_w <= VEH_ACCEL_NLL_RATIO_MAX * nll_o if nll_o > 0 else nll_w <= nll_o
    lines = [f"- best RL with context: **{bw}**; without: **{bo}**",
             f"- vehicle speed KS with context {ks:.2f} (<= {VEH_SPEED_KS_MAX}): "
             f"{'holds' if ks_ok else 'missed'}",
             f"- veh_accel forward NLL {nll_w:.2f} with context against {nll_o:.2f} without "
             f"(at most {VEH_ACCEL_NLL_RATIO_MAX:g} x, i.e. <= {VEH_ACCEL_NLL_RATIO_MAX * nll_o:.2f}): "
             f"{'holds' if ratio_ok else 'missed'}"]
    return lines, ks_ok and ratio_ok


def report(with_ctx: dict[str, Any], without: dict[str, Any]) -> str:
    bw, bo = best_rl(with_ctx), best_rl(without)
    lines = ["## Best RL variant of each study", ""]
    lines += feature_table(with_ctx["models"][bw], without["models"][bo], f"{bw} (context)", bo)
    shared = [n for n in with_ctx["models"] if n in without["models"] and n not in ("replay",)]
    for n in shared:
        lines += ["", f"## {n}, with and without context", ""]
        lines += feature_table(with_ctx["models"][n], without["models"][n], "context", "without")
    lines += ["", "## Issue 31's must-hold", ""]
    lines += must_hold(with_ctx, without)[0]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    docs = []
    for p in argv:
        try:
            docs.append(json.loads(Path(p).read_text(encoding="utf-8")))
        except (OSError, ValueError) as e:
            print(f"error: {p}: {e}", file=sys.stderr)
            return 2
    print(report(*docs), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
