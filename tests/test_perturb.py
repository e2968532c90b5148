"""Known changes to a frame (magcarrier.vision.perturb), against their definitions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.validation import ParameterError
from magcarrier.vision.perturb import cut_near, shifted, with_impulses, with_white_noise


def _blob(shape=(64, 80), centre=(37.3, 30.6), sigma=4.0, peak=60000.0):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    g = peak * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sigma**2))
    return np.rint(g).astype(np.uint16)


def _centroid(img):
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    w = img.astype(float)
    return np.array([(w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()])


@settings(max_examples=15, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_a_shifted_blob_s_centroid_moves_by_the_shift(dx, dy):
    """A Gaussian blob far from the edges: its intensity centroid moves by (dx, dy)."""
    img = _blob()
    moved = shifted(img, (dx, dy))
    assert moved.dtype == img.dtype and moved.shape == img.shape
    np.testing.assert_allclose(_centroid(moved) - _centroid(img), [dx, dy], atol=2e-3)


def test_no_shift_is_the_frame_itself():
    img = (np.random.default_rng(0).integers(0, 256, (20, 30))).astype(np.uint8)
    np.testing.assert_array_equal(shifted(img, (0.0, 0.0)), img)


def test_white_noise_has_its_sigma_and_no_bias():
    rng = np.random.default_rng(1)
    img = np.full((200, 300), 30000, np.uint16)
    out = with_white_noise(img, 250.0, rng).astype(float) - 30000
    assert abs(out.std() / 250.0 - 1) < 0.02 and abs(out.mean()) < 3 * 250 / np.sqrt(out.size)
    np.testing.assert_array_equal(with_white_noise(img, 0.0, rng), img)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_impulses_set_their_share_of_pixels_to_either_end(dtype):
    rng = np.random.default_rng(2)
    img = np.full((300, 400), 100, dtype)
    out = with_impulses(img, 0.02, rng)
    top = np.iinfo(dtype).max
    lo, hi = np.mean(out == 0), np.mean(out == top)
    sd = np.sqrt(0.01 * 0.99 / img.size)
    assert abs(lo - 0.01) < 4 * sd and abs(hi - 0.01) < 4 * sd
    assert np.all((out == img) | (out == 0) | (out == top)) and out.dtype == img.dtype


@pytest.mark.parametrize("side", ["left", "top", "right", "bottom"])
def test_a_cut_leaves_the_point_its_gap_from_that_edge(side):
    """The image spans −0.5 … W − 0.5: after the cut, the point is the gap (±0.5 px, the
    cut falls on a pixel boundary) from the new edge on that side, the other sides kept."""
    img = np.zeros((100, 120), np.uint8)
    point = np.array([61.3, 47.8])
    crop, (ox, oy) = cut_near(img, point, side, 10.0)
    x, y = point - (ox, oy)
    h, w = crop.shape
    gap = {"left": x + 0.5, "top": y + 0.5, "right": w - 0.5 - x, "bottom": h - 0.5 - y}[side]
    assert abs(gap - 10.0) <= 0.5
    assert (h == 100) == (side in ("left", "right")) and crop.flags["C_CONTIGUOUS"]


def test_a_cut_beyond_the_frame_is_none():
    img = np.zeros((100, 120), np.uint8)
    assert cut_near(img, (5.0, 50.0), "left", 10.0) is None
    assert cut_near(img, (115.0, 50.0), "right", 10.0) is None
    # a cut that would leave no pixel: none either
    assert cut_near(img, (130.0, 50.0), "left", 10.0) is None
    assert cut_near(img, (-10.0, 50.0), "right", 10.0) is None
    whole, offset = cut_near(img, (9.5, 50.0), "left", 10.0)  # the edge already there
    assert whole.shape == img.shape and offset == (0, 0)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda f: shifted(f, (0.0, 40.0)), "shift dy"),
        (lambda f: shifted(f, (np.nan, 0.0)), "shift"),
        (lambda f: shifted(f.astype(np.float32), (0.0, 0.0)), "frame"),
        (lambda f: with_white_noise(f, -1.0, np.random.default_rng()), "sigma"),
        (lambda f: with_impulses(f, 1.5, np.random.default_rng()), "share"),
        (lambda f: cut_near(f, (10.0, 10.0), "middle", 5.0), "side"),
        (lambda f: cut_near(f, (10.0, 10.0), "left", 0.0), "gap"),
        (lambda f: cut_near(f, (10.0,), "left", 5.0), "point"),
        (lambda f: cut_near(np.zeros((4, 4, 3), np.uint8), (1.0, 1.0), "left", 1.0), "frame"),
    ],
)
def test_bad_input_names_the_parameter(call, name):
    with pytest.raises(ParameterError, match=name):
        call(np.zeros((60, 80), np.uint8))
