"""The step-convergence study (pppauv_cosim.campaigns.convergence): the h → 0 limit and its
table."""
from __future__ import annotations

import math

import pytest

from pppauv_cosim.campaigns import convergence as C


def test_limit_is_exact_for_a_quadratic_in_h_and_declines_missing_values():
    hs = [0.01, 0.005, 0.002]
    assert C.limit(hs, [3.0 + 2.0 * h - 50.0 * h * h for h in hs]) == pytest.approx(3.0)
    assert C.limit(hs[:2], [1.0 + h for h in hs[:2]]) == pytest.approx(1.0)    # two steps: linear
    assert C.limit(hs, [1.0, None, 2.0]) is None
    assert C.limit(hs, [1.0, math.inf, 2.0]) is None


def test_table_has_a_column_per_step_and_the_limit():
    steps = [0.01, 0.005]
    runs = {h: {("v", c): {"max_abs_U": 5.0 + 10.0 * h} for c in C.CHANNELS} for h in steps}
    text = C.table(steps, runs, ["max_abs_U"])
    row = text.splitlines()[2]
    assert row.startswith("| v | max\\|U\\| |") and row.rstrip().endswith("| 5 5 5 5 5 |")
    assert "h = 0.01" in text and "h → 0" in text


def test_a_metric_that_vanishes_with_h_reads_zero():
    steps = [0.01, 0.005, 0.002]
    runs = {h: {("v", c): {"b": 0.57 * h + 1e-3 * h * h - 1e-7} for c in C.CHANNELS}
            for h in steps}
    assert C.table(steps, runs, ["b"]).splitlines()[2].rstrip().endswith("| ≈0 ≈0 ≈0 ≈0 ≈0 |")
