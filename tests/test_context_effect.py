"""bench/context_effect.py: issue 31's must-hold read from two studies' results (the best RL
variant of each by NLL; BC and the replay never count as RL)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import context_effect  # noqa: E402


def _model(nll: float, veh_accel_nll: float, veh_speed_ks: float) -> dict[str, Any]:
    return {"NLL": nll, "ADE": 1.0, "features": {"veh_accel": {"NLL": veh_accel_nll, "KS": 0.5},
                                                  "veh_speed": {"NLL": 1.0, "KS": veh_speed_ks}}}


def _study(**models: dict[str, Any]) -> dict[str, Any]:
    return {"models": {"replay": _model(0.5, -1.0, 0.0), "BC": _model(1.0, -0.9, 0.05), **models}}


def test_the_best_rl_variants_are_compared_and_bc_never_counts() -> None:
    without = _study(VMC=_model(40.0, 300.0, 0.5), NC=_model(90.0, 100.0, 0.2))  # best: VMC (NLL 40)
    holds = _study(VMC=_model(20.0, 150.0, 0.3), MC=_model(30.0, 1.0, 0.9))
    assert context_effect.best_rl(without) == "VMC"
    assert context_effect.must_hold(holds, without)[1]  # 150 <= 0.5 * 300 and KS 0.3 <= 0.3
    assert not context_effect.must_hold(_study(VMC=_model(20.0, 151.0, 0.3)), without)[1]
    assert not context_effect.must_hold(_study(VMC=_model(20.0, 150.0, 0.31)), without)[1]
    assert "| veh_accel | 0.50 | 0.50 | 150.00 | 300.00 |" in context_effect.report(holds, without)
