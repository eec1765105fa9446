"""The population a model is scored (evaluated, exported, replayed) at, and how it is labelled.

Why one function: the evaluation report, the study and the exporter each chose it, and two
of them labelled an unfitted model differently (issue 29). A fit result wins; without one a
variant that has non-policy parameters is scored at the midpoint of the paper's ranges, and
one that has none (NC) at the midpoint too, which it never reads.
"""

from __future__ import annotations

from pedmujoco.humans.params import Population
from pedmujoco.task.variants import Variant

UNFITTED = "midpoint of the paper's ranges (not fitted)"
"""The label of a model that has parameters but no fit result: one wording everywhere."""


def scoring_population(variant: Variant, fitted: Population | None = None,
                       source: str | None = None) -> tuple[Population, str]:
    """``(population, label)``: ``fitted`` (labelled ``fitted: SOURCE``) or the midpoint."""
    if fitted is not None:
        return fitted, f"fitted: {source}" if source else "fitted"
    if not variant.params:
        return Population.midpoint(), f"n/a ({variant.name} uses no non-policy parameter)"
    return Population.midpoint(), UNFITTED
