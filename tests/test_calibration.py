"""Calibration: pixels ↔ reservoir frame (round trips, axes, constructors, errors)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.validation import ParameterError
from magcarrier.vision.pixel_calibration import (
    DEFAULT_PIXEL_SIZE,
    PARTICLE_DIAMETER,
    Calibration,
    require_point,
)

cals = st.builds(
    Calibration,
    pixel_size=st.floats(1e-6, 2e-5),
    width=st.integers(16, 2000),
    height=st.integers(16, 2000),
    origin=st.tuples(st.floats(-5e-3, 5e-3), st.floats(-5e-3, 5e-3)),
    rotation=st.floats(-math.pi, math.pi),
)


@given(cal=cals, xy=st.lists(st.floats(-5e-3, 5e-3), min_size=2, max_size=2))
def test_round_trip(cal, xy):
    xy = np.array(xy)
    np.testing.assert_allclose(cal.to_world(cal.to_pixels(xy)), xy, atol=1e-12)


@given(cal=cals)
def test_similarity_preserves_distances(cal):
    px = np.array([[0.0, 0.0], [3.0, 4.0]])
    w = cal.to_world(px)
    assert np.linalg.norm(w[1] - w[0]) == pytest.approx(5.0 * cal.pixel_size)


def test_axes_of_a_camera_looking_down():
    cal = Calibration()
    np.testing.assert_allclose(cal.to_world([319.5, 239.5]), [0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cal.to_world([320.5, 239.5]), [cal.pixel_size, 0.0], atol=1e-15)
    # rows grow downwards, reservoir y grows up
    np.testing.assert_allclose(cal.to_world([319.5, 240.5]), [0.0, -cal.pixel_size], atol=1e-15)


def test_rotation_quarter_turn():
    cal = Calibration(rotation=math.pi / 2)
    np.testing.assert_allclose(cal.to_world([320.5, 239.5]), [0.0, cal.pixel_size], atol=1e-15)


def test_default_field_holds_the_whole_roi():
    cal = Calibration()
    assert cal.pixel_size == DEFAULT_PIXEL_SIZE
    corners = np.array([[-1.5e-3, -1.5e-3], [1.5e-3, -1.5e-3], [1.5e-3, 1.5e-3], [-1.5e-3, 1.5e-3]])
    assert np.all(cal.contains(corners, margin=PARTICLE_DIAMETER / 2))
    fov = cal.field_of_view
    assert fov[0] >= 3e-3 and fov[1] >= 3e-3
    assert not cal.contains([0.0, 2e-3])


def test_from_particle_known_diameter():
    cal = Calibration.from_particle(radius_px=8.0, width=320, height=240)
    assert cal.pixel_size == pytest.approx(PARTICLE_DIAMETER / 16.0)
    assert cal.length_to_pixels(PARTICLE_DIAMETER) == pytest.approx(16.0)


@given(cal=cals, seed=st.integers(0, 1000))
def test_from_points_recovers_the_transform(cal, seed):
    rng = np.random.default_rng(seed)
    world = rng.uniform(-2e-3, 2e-3, (5, 2))
    fit = Calibration.from_points(cal.to_pixels(world), world, cal.width, cal.height)
    probe = rng.uniform(-3e-3, 3e-3, (4, 2))
    np.testing.assert_allclose(fit.to_pixels(probe), cal.to_pixels(probe), atol=1e-6)
    assert fit.pixel_size == pytest.approx(cal.pixel_size, rel=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pixel_size": 0.0},
        {"pixel_size": float("nan")},
        {"width": 4},
        {"height": 2.5},
        {"rotation": 4.0},
        {"center_px": (1.0, 2.0, 3.0)},
        {"origin": (float("nan"), 0.0)},
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(ParameterError):
        Calibration(**kwargs)


def test_bad_inputs():
    cal = Calibration()
    with pytest.raises(ValueError, match="px"):
        cal.to_world([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="xy"):
        cal.to_pixels([np.nan, 0.0])
    with pytest.raises(ValueError, match="margin"):
        cal.contains([0.0, 0.0], margin=-1.0)
    with pytest.raises(ValueError, match="radius_px"):
        Calibration.from_particle(0.0)
    with pytest.raises(ValueError, match="pixels"):
        Calibration.from_points([[0.0, 0.0]], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="world"):
        Calibration.from_points([[0.0, 0.0], [1.0, 1.0]], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="distinct"):
        Calibration.from_points([[1.0, 1.0], [1.0, 1.0]], [[0.0, 0.0], [1e-3, 0.0]])


def test_require_point():
    p = require_point("where", (1, 2.5), "px")
    assert p.dtype == np.float64 and p.shape == (2,)
    np.testing.assert_array_equal(p, [1.0, 2.5])
    for bad in ([1.0], [[1.0, 2.0]], [np.inf, 0.0], [0.0, np.nan], 3.0):
        with pytest.raises(ParameterError, match=r"where.*2 finite px"):
            require_point("where", bad, "px")


@given(
    st.floats(1e-6, 5e-5),
    st.floats(-math.pi, math.pi),
    st.floats(20.0, 600.0),
    st.floats(0.0, 400.0),
    st.floats(0.0, 400.0),
)
def test_from_length_recovers_the_pixel_size(pixel_size, angle, length_px, x0, y0):
    """Two marks a known distance apart, in any direction: pixel size = length / distance."""
    p0 = np.array([x0, y0])
    p1 = p0 + length_px * np.array([math.cos(angle), math.sin(angle)])
    cal = Calibration.from_length(p0, p1, length_px * pixel_size, width=800, height=600)
    assert cal.pixel_size == pytest.approx(pixel_size, rel=1e-9)
    assert (cal.width, cal.height) == (800, 600)
    # and the mapped marks are that far apart on the water plane
    w = cal.to_world(np.array([p0, p1]))
    assert np.linalg.norm(w[1] - w[0]) == pytest.approx(length_px * pixel_size, rel=1e-9)


def test_from_length_reservoir_width():
    """The reservoir's 10 mm width spanning 1428.6 px gives 7.0 µm/px."""
    cal = Calibration.from_length((10.0, 240.0), (1438.571428, 240.0), 10e-3)
    assert cal.pixel_size == pytest.approx(7.0e-6, rel=1e-6)


def test_from_length_errors():
    with pytest.raises(ParameterError, match="p1"):
        Calibration.from_length((3.0, 4.0), (3.0, 4.0), 1e-3)
    with pytest.raises(ParameterError, match="length"):
        Calibration.from_length((0.0, 0.0), (10.0, 0.0), 0.0)
    with pytest.raises(ParameterError, match="p0"):
        Calibration.from_length((np.nan, 0.0), (10.0, 0.0), 1e-3)
