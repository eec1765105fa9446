"""The per-step constants change the cost of the arithmetic, never its result."""

from __future__ import annotations

import numpy as np
import pytest

from pedmujoco.tools.numeric import any_true, const


def test_const_arithmetic_is_bit_identical_to_python_floats() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=1000) * 10.0 ** rng.integers(-8, 8, size=1000)
    for x in (0.1, -2.5, np.pi, 1e-9, 7.633):
        c = const(x)
        for op in (np.add, np.subtract, np.multiply, np.true_divide, np.minimum, np.maximum):
            np.testing.assert_array_equal(op(a, c), op(a, x))
        np.testing.assert_array_equal(a % c, a % x)
        np.testing.assert_array_equal(a > c, a > x)


def test_const_is_read_only() -> None:
    c = const(1.0)
    with pytest.raises(ValueError):
        c[...] = 2.0


@pytest.mark.parametrize("n", [0, 1, 3, 64])
def test_any_true_matches_any(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(20):
        m = rng.random(n) < 0.05
        assert any_true(m) is bool(m.any())
