"""The clutter coefficient on cases computed by hand."""

import math

import numpy as np
import pytest

from tamp_rearr.sim.clutter import clutter_coefficient


def test_two_objects():
    # Each object's x is predicted as the other's x (and y likewise): residual sqrt(2) each.
    assert clutter_coefficient([(0, 0), (1, 1)], k=1) == pytest.approx(-math.log(math.sqrt(2)))


def test_three_on_a_line_k1_and_k2():
    P = [(0, 0), (1, 1), (2, 2)]
    # k=1: every object is predicted by a neighbour one unit away on both axes.
    assert clutter_coefficient(P, k=1) == pytest.approx(-math.log(math.sqrt(2)))
    # k=2: ends are predicted by the mean (1.5) of the others: residual 1.5*sqrt(2); the middle
    # one exactly (0); the mean residual is sqrt(2) again.
    assert clutter_coefficient(P, k=2) == pytest.approx(-math.log(math.sqrt(2)))


def test_regression_uses_the_other_axis():
    # Objects 0 and 1 share y = 0, so object 0's x is predicted from object 1 (x = 3), not
    # from object 2 which is nearer in x. Residuals by hand with k = 1:
    P = np.array([(0.0, 0.0), (3.0, 0.0), (0.5, 4.0)])
    # i=0: x_hat = 3 (nearest y: obj 1), y_hat = 4 (nearest x: obj 2)   -> hypot(3, 4) = 5
    # i=1: x_hat = 0 (nearest y: obj 0), y_hat = 4 (nearest x: obj 2)   -> hypot(3, 4) = 5
    # i=2: x_hat = 0 (nearest y: obj 0 and 1 tie, stable -> 0), y_hat = 0 (nearest x: 0) -> hypot(0.5, 4)
    expected = (5 + 5 + math.hypot(0.5, 4)) / 3
    assert clutter_coefficient(P, k=1) == pytest.approx(-math.log(expected))


def test_length_unit_shifts_by_its_log():
    P = np.random.default_rng(1).uniform(0, 0.5, (8, 2))
    assert clutter_coefficient(P, length_unit=0.6) == pytest.approx(clutter_coefficient(P) + math.log(0.6))


def test_a_heap_is_more_cluttered_than_a_spread():
    rng = np.random.default_rng(0)
    heap = 0.45 + rng.uniform(-0.05, 0.05, (15, 2))
    spread = rng.uniform(0.0, 0.6, (15, 2))
    assert clutter_coefficient(heap) > clutter_coefficient(spread) + 1.0


def test_needs_two_objects():
    with pytest.raises(ValueError):
        clutter_coefficient([(0, 0)])
