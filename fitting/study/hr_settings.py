"""The study's human-regulariser settings from its command line, checked (issue 32):
``--hr-lambdas``, ``--hr-sweep-variant``, ``--hr-bc``.

Why a module of its own: these options mean something only with ``_hr`` models, and then
they decide the sweep's tasks; without ``_hr`` models each of them is refused, and the
study's settings keep no trace of the option (``StudySettings.hr`` empty), so a study
folder made before it stays the same study. ``ValueError`` messages name the option;
``fitting.study.checks`` turns them into the command's ``error:`` line.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fitting.study.hr_sweep import base_variant, is_hr
from fitting.study.profiles import HR_LAMBDAS, HR_SWEEP_VARIANT

OPTIONS = (("hr_lambdas", "--hr-lambdas"), ("hr_sweep_variant", "--hr-sweep-variant"), ("hr_bc", "--hr-bc"))
BC_JSON = "bc.json"  # training.bc.folder's (not imported: it brings torch into the checks)


def parse_lambdas(text: str) -> list[float]:
    """Distinct numbers >= 0, 0 among them (the plain variant: the sweep's reference) and one
    > 0 at least; ascending."""
    what = f"--hr-lambdas {text!r}"
    vals = []
    for x in (x.strip() for x in text.split(",")):
        try:
            v = float(x)
        except ValueError:
            raise ValueError(f"{what}: expected comma-separated numbers >= 0, got {x!r}") from None
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{what}: every weight must be a finite number >= 0, got {x!r}")
        vals.append(v)
    if len(set(vals)) != len(vals):
        raise ValueError(f"{what}: a weight is repeated")
    if 0.0 not in vals or max(vals) <= 0:
        raise ValueError(f"{what}: needs 0 (the plain variant, the sweep's reference) and at least "
                         "one weight > 0")
    return sorted(vals)


def bc_folder(text: str) -> dict[str, str]:
    """``--hr-bc``: a BC folder (``python -m training.bc``); its absolute path and the SHA-256
    of what defines the policy (bc.json and its state file), so a changed folder under the same
    name is a changed setting."""
    p = Path(text)
    meta = p / BC_JSON
    if not meta.is_file():
        raise ValueError(f"--hr-bc {text}: not a BC folder (no {BC_JSON}; `python -m training.bc` "
                         "writes one)")
    try:
        state = p / str(json.loads(meta.read_text(encoding="utf-8")).get("state_file", "bc_state.pt"))
        h = hashlib.sha256()
        for f in (meta, state):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as e:
        raise ValueError(f"--hr-bc {text}: unreadable BC folder ({type(e).__name__}: {e})") from None
    return {"path": str(p.resolve()), "sha256": h.hexdigest()}


def hr_settings(a: Any, variants: Sequence[str], profile: str) -> dict[str, Any]:
    """``StudySettings.hr`` of the command line ``a`` (argparse's namespace): empty without
    ``_hr`` models; else the swept weights (the profile's unless ``--hr-lambdas``), the swept
    variant (a plain one among ``variants``: its own training is lambda = 0) and the BC the
    ``_hr`` models are kept near (None: each seed's BC task)."""
    given = {opt: getattr(a, attr, None) for attr, opt in OPTIONS}
    if not any(is_hr(v) for v in variants):
        extra = [opt for opt, v in given.items() if v is not None]
        if extra:
            raise ValueError(f"{extra[0]}: only with a _hr model in --variants (e.g. VMC_hr); "
                             f"--variants {','.join(variants)} has none")
        return {}
    lambdas = (parse_lambdas(given["--hr-lambdas"]) if given["--hr-lambdas"] is not None
               else list(HR_LAMBDAS[profile]))
    sweep = given["--hr-sweep-variant"] or HR_SWEEP_VARIANT
    plain = [v for v in variants if not is_hr(v)]
    if sweep not in plain:
        hint = f"add {base_variant(sweep)} to --variants" if not is_hr(sweep) else "name a plain variant"
        default = "" if given["--hr-sweep-variant"] else " (the default)"
        raise ValueError(f"--hr-sweep-variant {sweep}{default}: the sweep's lambda = 0 is that variant's own "
                         f"training, so it must be a plain variant among --variants "
                         f"({', '.join(plain) or 'none'}); {hint}")
    bc = None if given["--hr-bc"] is None else bc_folder(given["--hr-bc"])
    return {"lambdas": lambdas, "sweep_variant": sweep, "bc": bc}
