"""Turning and peak curvature of a path, against closed forms."""

import math

import numpy as np
import pytest

from magcarrier.planning.curvature import path_curvature
from magcarrier.validation import ParameterError


def test_curvature_of_an_arc_is_one_over_its_radius():
    r, angle = 0.5e-3, math.pi / 2
    th = np.linspace(0.0, angle, 400)
    path = np.column_stack([r * np.cos(th), r * np.sin(th)])
    turning, kappa = path_curvature(path)
    # chords every 20 µm: the turning misses half a chord angle at each end (1/40 here)
    assert turning == pytest.approx(angle, rel=0.03)
    assert kappa == pytest.approx(1.0 / r, rel=0.02)


def test_curvature_of_a_straight_path_is_zero():
    path = np.column_stack([np.linspace(0, 1e-3, 50), np.zeros(50)])
    assert path_curvature(path) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_a_corner_counts_as_its_angle_over_one_spacing():
    path = np.array([[0.0, 0.0], [1e-3, 0.0], [1e-3, 1e-3]])
    turning, kappa = path_curvature(path, spacing=50e-6)
    assert turning == pytest.approx(math.pi / 2, rel=1e-9)
    assert kappa == pytest.approx((math.pi / 2) / 50e-6, rel=0.05)
    assert path_curvature(path[:2]) == (0.0, 0.0)
    with pytest.raises(ParameterError, match="spacing"):
        path_curvature(path, spacing=0.0)
