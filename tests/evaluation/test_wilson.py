"""Wilson score intervals of success rates."""

from __future__ import annotations

import pytest

from demoformer.evaluation.evaluate import wilson_interval


def test_wilson_interval_known_values() -> None:
    for (k, n), (low, high) in {
        (0, 10): (0.0, 0.27754),
        (10, 10): (0.72246, 1.0),
        (5, 10): (0.23659, 0.76341),
        (50, 100): (0.40383, 0.59617),
    }.items():
        assert wilson_interval(k, n) == pytest.approx((low, high), abs=1e-5)
    assert wilson_interval(0, 0) == (0.0, 1.0)
