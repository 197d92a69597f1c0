"""Turning an object's mask onto its goal mask (perception/registration.py)."""

import numpy as np
import pytest

from tamp_rearr.perception.registration import STEP, register


def tool(shape, x0, y0, yaw):
    """A screwdriver seen from above, in cells: a wide handle and a thin blade."""
    yy, xx = np.indices(shape)
    u = (xx - x0) * np.cos(yaw) + (yy - y0) * np.sin(yaw)
    v = -(xx - x0) * np.sin(yaw) + (yy - y0) * np.cos(yaw)
    return ((u > -27) & (u < -4) & (np.abs(v) < 4)) | ((u >= -4) & (u < 27) & (np.abs(v) < 1.2))


@pytest.mark.parametrize("turn", [0.0, 2.0, -2.6])
def test_the_best_turn_is_the_tools_turn_and_end_for_end_overlaps_far_less(turn):
    r = register(tool((150, 120), 40, 50, 0.3), tool((150, 120), 80, 90, 0.3 + turn))
    assert abs((r.best - turn + np.pi) % (2 * np.pi) - np.pi) <= STEP
    assert r.best_overlap > 0.7  # the 5-degree steps and the 2-cell blade cost some overlap
    assert r.overlap_at(turn + np.pi) < r.best_overlap - 0.3


def test_a_disc_registers_equally_well_at_every_turn_and_empty_masks_not_at_all():
    yy, xx = np.indices((80, 80))
    disc = np.hypot(xx - 40, yy - 40) < 15
    r = register(disc, np.roll(disc, 7, axis=1))
    assert r.overlap.min() > 0.9
    assert register(np.zeros((10, 10), bool), disc[:10, :10]).best_overlap == 0.0
