import numpy as np

from tamp_rearr.sim.footprint import inside, narrowest_width, overlap, place

SQUARE = np.array([(-0.05, -0.05), (0.05, -0.05), (0.05, 0.05), (-0.05, 0.05)])


def test_overlap_and_gap():
    a = place(SQUARE, 0.0, 0.0, 0.0)
    assert overlap(a, place(SQUARE, 0.09, 0.0, 0.0))
    assert not overlap(a, place(SQUARE, 0.11, 0.0, 0.0))
    assert overlap(a, place(SQUARE, 0.105, 0.0, 0.0), gap=0.01)  # closer than the gap
    # Turned 45 degrees, a square's corner reaches 0.0707 from its centre.
    assert overlap(a, place(SQUARE, 0.115, 0.0, np.pi / 4))
    assert not overlap(a, place(SQUARE, 0.125, 0.0, np.pi / 4))


def test_inside_bounds():
    assert inside(place(SQUARE, 0.5, 0.0, 0.3), (0.25, 0.7), (-0.3, 0.3))
    assert not inside(place(SQUARE, 0.68, 0.0, 0.0), (0.25, 0.7), (-0.3, 0.3))


def test_the_narrowest_width_of_an_outline_does_not_depend_on_how_it_is_turned():
    box = np.array([(0.0, 0.0), (0.11, 0.0), (0.11, 0.036), (0.0, 0.036)])  # a pudding box on its side
    for yaw in (0.0, 0.4, 1.3, 2.9):
        assert abs(narrowest_width(place(box, 0.3, -0.1, yaw)) - 0.036) < 1e-6
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    disc = 0.033 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    assert abs(narrowest_width(disc) - 0.066) < 0.001  # a can's outline: its diameter

