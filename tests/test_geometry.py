"""Exact distances and gradients against brute force and finite differences."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.planning.geometry import (
    SegmentSet,
    point_circle_distance,
    point_segment_distance,
    segment_circle_clearance,
    segment_segment_distance,
    segments_cross,
    segments_intersect,
)
from magcarrier.validation import ParameterError

coord = st.floats(-2e-3, 2e-3, allow_nan=False)
point = st.tuples(coord, coord).map(np.array)


def _dense(a, b, n=20001):
    u = np.linspace(0, 1, n)[:, None]
    return a + u * (b - a)


def test_circle_distance_closed_form():
    d, g = point_circle_distance([[3.0, 4.0], [0.0, 0.5]], [[0.0, 0.0]], [1.0])
    np.testing.assert_allclose(d[:, 0], [4.0, -0.5])
    np.testing.assert_allclose(g[0, 0], [0.6, 0.8])
    np.testing.assert_allclose(g[1, 0], [0.0, 1.0])


def test_circle_gradient_zero_at_centre():
    d, g = point_circle_distance([1.0, 2.0], [[1.0, 2.0]], [0.5])
    assert d[0] == -0.5
    np.testing.assert_array_equal(g[0], [0.0, 0.0])


@given(point, point, point)
def test_segment_distance_matches_brute_force(p, a, b):
    d, _ = point_segment_distance(p, a[None], b[None])
    ref = np.min(np.hypot(*(p - _dense(a, b)).T))
    assert d[0] <= ref + 1e-15
    assert d[0] >= ref - np.hypot(*(b - a)) / 20000 - 1e-15


@given(point, point, point)
def test_segment_gradient_matches_finite_differences(p, a, b):
    d, g = point_segment_distance(p, a[None], b[None])
    if d[0] < 1e-5:  # gradient jumps on the segment
        return
    # the Hessian jumps where the nearest point switches from an end to the interior:
    # a central difference across that line errs by up to h / (4 d), so keep h << d
    h = 1e-10
    fd = [
        (
            point_segment_distance(p + e, a[None], b[None])[0][0]
            - point_segment_distance(p - e, a[None], b[None])[0][0]
        )
        / (2 * h)
        for e in (np.array([h, 0.0]), np.array([0.0, h]))
    ]
    np.testing.assert_allclose(g[0], fd, atol=1e-5)


@given(point, st.tuples(coord, coord).map(np.array), st.floats(1e-5, 1e-3))
def test_circle_gradient_matches_finite_differences(p, c, r):
    _, g = point_circle_distance(p, c[None], [r])
    if np.hypot(*(p - c)) < 1e-5:
        return
    h = 1e-10
    fd = [
        (
            point_circle_distance(p + e, c[None], [r])[0][0]
            - point_circle_distance(p - e, c[None], [r])[0][0]
        )
        / (2 * h)
        for e in (np.array([h, 0.0]), np.array([0.0, h]))
    ]
    np.testing.assert_allclose(g[0], fd, atol=1e-5)


def test_degenerate_segment_is_a_point():
    d, g = point_segment_distance([3.0, 4.0], [[0.0, 0.0]], [[0.0, 0.0]])
    assert d[0] == pytest.approx(5.0)
    np.testing.assert_allclose(g[0], [0.6, 0.8])


def test_on_segment_gradient_is_zero():
    d, g = point_segment_distance([0.5, 0.0], [[0.0, 0.0]], [[1.0, 0.0]])
    assert d[0] == 0.0
    np.testing.assert_array_equal(g[0], [0.0, 0.0])


def test_batch_shapes():
    pts = np.zeros((4, 3, 2))
    d, g = point_segment_distance(pts, np.zeros((5, 2)), np.ones((5, 2)))
    assert d.shape == (4, 3, 5) and g.shape == (4, 3, 5, 2)
    d, g = point_circle_distance(pts, np.ones((2, 2)), np.ones(2))
    assert d.shape == (4, 3, 2) and g.shape == (4, 3, 2, 2)


@pytest.mark.slow
@given(point, point, point, point)
def test_segment_segment_distance_matches_brute_force(p0, p1, q0, q1):
    d = segment_segment_distance(p0, p1, q0, q1)[0, 0]
    ps = _dense(p0, p1, 801)
    qs = _dense(q0, q1, 801)
    ref = np.min(np.hypot(*(ps[:, None] - qs[None]).transpose(2, 0, 1)))
    tol = (np.hypot(*(p1 - p0)) + np.hypot(*(q1 - q0))) / 800 + 1e-15
    assert d <= ref + 1e-15
    assert d >= ref - tol


def test_crossing_touching_parallel():
    cross = segment_segment_distance([[-1.0, 0.0]], [[1.0, 0.0]], [[0.0, -1.0]], [[0.0, 1.0]])
    assert cross[0, 0] == 0.0
    par = segment_segment_distance([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 2.0]], [[1.0, 2.0]])
    assert par[0, 0] == pytest.approx(2.0)
    # T-junction touches but does not cross
    t = ([[-1.0, 0.0]], [[1.0, 0.0]], [[0.0, 0.0]], [[0.0, 1.0]])
    assert segments_intersect(*t)[0, 0]
    assert not segments_cross(*t)[0, 0]
    assert segments_cross([[-1.0, 0.0]], [[1.0, 0.0]], [[0.0, -1.0]], [[0.0, 1.0]])[0, 0]
    assert not segments_intersect([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 2.0]], [[1.0, 2.0]])[0, 0]


@given(point, point, st.tuples(coord, coord).map(np.array), st.floats(1e-5, 1e-3))
def test_segment_circle_clearance_matches_brute_force(p0, p1, c, r):
    d = segment_circle_clearance(p0, p1, c[None], [r])[0, 0]
    ref = np.min(np.hypot(*(_dense(p0, p1) - c).T)) - r
    assert d <= ref + 1e-15
    assert d >= ref - np.hypot(*(p1 - p0)) / 20000 - 1e-15


def test_segment_through_circle_has_negative_clearance():
    # both end points outside, the segment passes through the centre
    d = segment_circle_clearance([[-2.0, 0.0]], [[2.0, 0.0]], [[0.0, 0.0]], [1.0])
    assert d[0, 0] == pytest.approx(-1.0)


@given(point, point, point, point)
def test_prepared_segment_set_is_the_brute_force_distance(p, a, b, c):
    segs = SegmentSet(np.array([a, c]), np.array([b, c]))  # a segment and a point
    d, g = segs.distance(p)
    for k, (x, y) in enumerate(((a, b), (c, c))):
        assert d[k] == pytest.approx(np.hypot(*(_dense(x, y) - p).T).min(), abs=1e-7)
    np.testing.assert_array_equal(np.linalg.norm(g, axis=-1) > 0, d > 0)
    assert segs.a.flags.writeable is False and segs._den.flags.writeable is False


def test_segment_set_errors():
    with pytest.raises(ParameterError, match=r"(?s)b = .* must be an array of shape \(2, 2\)"):
        SegmentSet(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(ParameterError, match="a = "):
        SegmentSet([[np.nan, 0.0]], [[0.0, 0.0]])
    with pytest.raises(ParameterError, match="b = "):
        point_segment_distance([0.0, 0.0], [[0.0, 0.0]], [[0.0, 0.0, 1.0]])
