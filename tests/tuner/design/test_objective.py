"""The tuner's objective on hand-made metrics: the worst relative margin first, then the worst settling time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tuner.design.objective import score
from tuner.judge.spec import load_spec

PITCH = load_spec().requirements("pitch")  # rise 1.5 s, settling 2 s, overshoot 10 %, sse 0.5 %, |u| 50 PWM


def test_score_by_hand() -> None:
    # metric order: rise s, settling s, overshoot %, sse %, peak |u| PWM
    passing = [[1.0, 1.5, 5.0, 0.1, 10.0], [0.75, 1.0, 2.0, 0.0, 25.0]]
    # margins: (1.5-1)/1.5, (2-1.5)/2 = 0.25, ... and 0.5, 0.5, 0.8, 1, 0.5: the worst is 0.25;
    # the worst settling 1.5 s is 0.75 of its limit, weighted 1e-3
    [s] = score(np.array([passing]), PITCH)
    assert s == pytest.approx(0.25 - 1e-3 * 0.75, abs=1e-15)


def test_designs_are_ranked_passing_then_nearly_then_never_settling_then_diverged() -> None:
    passing = [[1.0, 1.5, 5.0, 0.1, 10.0]]
    overshooting = [[1.0, 1.5, 11.0, 0.1, 10.0]]  # margin (10 - 11)/10 = -0.1
    never_settles = [[1.0, math.inf, 5.0, 0.3, 10.0]]  # ranked at -1 - sse/100, settling counted as 10 limits
    diverged = [[math.nan] * 5]
    scores = score(np.array([passing, overshooting, never_settles, diverged]), PITCH)
    assert scores[1] == pytest.approx(-0.1 - 1e-3 * 0.75, abs=1e-12)
    assert scores[2] == pytest.approx(-1.003 - 1e-3 * 10, abs=1e-12)
    assert scores[3] <= -1e6
    assert list(np.argsort(-scores)) == [0, 1, 2, 3]


def test_among_equal_margins_the_faster_settling_wins() -> None:
    # the overshoot margin (0.5) binds both; settling 1.0 s or 0.8 s leaves a larger settling margin either way
    slow = [[0.5, 1.0, 5.0, 0.0, 10.0]]
    fast = [[0.5, 0.8, 5.0, 0.0, 10.0]]
    s_slow, s_fast = score(np.array([slow, fast]), PITCH)
    assert s_fast > s_slow and s_fast - s_slow == pytest.approx(1e-3 * 0.2 / 2.0, rel=1e-9)
