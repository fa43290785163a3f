"""Metrics helpers: refined minima and per-cycle slide distance."""

import numpy as np
import pytest

from twolink.control.flight import interior_minima
from twolink.experiment.metrics import lowest


def test_lowest_is_independent_of_the_sample_rate():
    def h(t):
        return 0.3 + 0.5 * (t - 0.137) ** 2 - 0.2 * np.sin(9 * t)

    def dh(t):
        return (t - 0.137) - 1.8 * np.cos(9 * t)

    fine = np.linspace(0, 1, 200001)
    truth = h(fine).min()
    for n in (12, 40, 200):
        t = np.linspace(0, 1, n)
        assert lowest(t, h(t), dh(t)) == pytest.approx(truth, abs=2e-4)
        assert lowest(t, h(t), dh(t)) < h(t).min() - 1e-4 or n == 200  # refinement below the samples
    # interior only: the end points (here the lowest values) do not count
    t = np.linspace(0, 1, 40)
    ramp = 1 - (t - 0.5) ** 2
    assert lowest(t, ramp, -2 * (t - 0.5), interior=True) == np.inf
    assert lowest(t, ramp, -2 * (t - 0.5)) == pytest.approx(0.75)


def test_interior_minima_excludes_end_points():
    s = np.linspace(0, 1, 101)
    foot = np.sin(np.pi * s) * (1.2 - np.cos(4 * np.pi * s))
    lows = interior_minima(foot)
    assert lows.size == 1 and lows[0] == pytest.approx(foot[50])
