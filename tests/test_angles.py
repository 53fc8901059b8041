"""The package's one wrap convention, (-pi, pi] (safeyaw.angles), against IEEE remainder
(math.remainder) as the oracle."""

from __future__ import annotations

import math

import numpy as np

from safeyaw.angles import TWO_PI, wrap_pi


def test_the_ends_of_the_interval():
    assert wrap_pi(math.pi) == math.pi
    assert wrap_pi(-math.pi) == math.pi
    assert wrap_pi(0.0) == 0.0 and isinstance(wrap_pi(0.0), float)
    assert wrap_pi(3 * math.pi) == math.pi


def test_against_ieee_remainder():
    rng = np.random.default_rng(7)
    a = np.concatenate([rng.uniform(-50, 50, 5000), rng.uniform(-1e3, 1e3, 1000)])
    w = wrap_pi(a)
    assert isinstance(w, np.ndarray) and w.shape == a.shape
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    oracle = np.array([math.remainder(x, TWO_PI) for x in a])
    oracle[oracle <= -math.pi] += TWO_PI
    # the same angle: equal up to the rounding of a + pi (a few ulps of |a|)
    assert np.max(np.abs(w - oracle) / (1.0 + np.abs(a))) < 1e-14
    assert np.all(np.abs(np.sin(w) - np.sin(a)) < 1e-12 * (1.0 + np.abs(a)))


def test_shapes_are_kept():
    grid = np.linspace(-10, 10, 12).reshape(3, 4)
    assert wrap_pi(grid).shape == (3, 4)
