"""Particles near the image border, on frames we did not draw: trackpy's brightfield beads
(known centres) and the real brightfield frames cropped so that a bead lies near an edge.

A bead's segmented blob holds its fringe, which reaches the border well before the bead
does; the detector keeps such a blob and decides on the refined circle, which must lie in
the frame with a whole pixel to spare. trackpy's ``locate`` is the independent reference:
it drops features within a radius of the edge.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magcarrier.vision.detect import DetectorParams, detect, detect_all
from magcarrier.vision.perturb import cut_near
from magcarrier.vision.real_frames import (
    TRACKPY_DIAMETER,
    TRACKPY_MINMASS,
    default_frames_dir,
    load_frames,
)

trackpy = pytest.importorskip("trackpy")
trackpy_artificial = pytest.importorskip("trackpy.artificial")

FRAMES = default_frames_dir()
needs_real = pytest.mark.skipif(not FRAMES.is_dir(), reason=f"{FRAMES} absent")
SHAPE = (200, 240)  # rows, columns


def _drawn_near(side: int, edge_gap: float, radius: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """A trackpy-drawn ring bead whose centre is ``edge_gap`` px from one image edge
    (side 0 left, 1 top, 2 right, 3 bottom; the image spans −0.5 … W − 0.5), jittered by
    ±0.5 px: the frame and the centre ``(column, row)``."""
    along = rng.uniform(60, 140)
    h, w = SHAPE
    x, y = [(edge_gap - 0.5, along), (along, edge_gap - 0.5),
            (w - 0.5 - edge_gap, along), (along, h - 0.5 - edge_gap)][side]  # fmt: skip
    xy = np.array([x, y]) + rng.uniform(-0.5, 0.5, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        img = trackpy_artificial.draw_features_brightfield(
            SHAPE, [(xy[1], xy[0])], (radius, radius), noise_level=int(rng.integers(5, 31))
        )
    return img, xy


def _near(dets, xy, within):
    return [d for d in dets if np.hypot(d.x - xy[0], d.y - xy[1]) < within]


@pytest.mark.parametrize("radius", [7.3, 10.6])
@pytest.mark.parametrize("gap_in_radii", [1.3, 1.6])
def test_a_bead_near_the_border_is_measured_as_well_as_one_inside(radius, gap_in_radii):
    """Its edge 0.3–0.6 radii from the border on each of the four sides: found every time,
    centre within 0.2 px of the drawn one and radius within 5 % (the accuracy inside the
    frame, ``test_trackpy_brightfield_centre_and_radius``). Blobs that touched the border
    used to be dropped: a 7.3 px bead was lost below 1.6 radii."""
    rng = np.random.default_rng(int(radius * 10 + gap_in_radii * 100))
    for side in range(4):
        for _ in range(3):
            img, xy = _drawn_near(side, gap_in_radii * radius, radius, rng)
            got = _near(detect_all(img), xy, radius)
            assert len(got) == 1, (side, xy)
            assert np.hypot(got[0].x - xy[0], got[0].y - xy[1]) <= 0.2
            assert abs(got[0].radius / radius - 1.0) <= 0.05
            one = detect(img)
            assert one is not None and np.hypot(one.x - xy[0], one.y - xy[1]) <= 0.2


@pytest.mark.parametrize("subpixel", [True, False])
@pytest.mark.parametrize("gap_in_radii", [0.5, 0.8, 1.0])
def test_a_bead_the_border_cuts_is_not_reported(gap_in_radii, subpixel):
    """Its centre within a radius of the border: the frame holds part of it, whose centre
    would be wrong; nothing is reported there."""
    rng = np.random.default_rng(7)
    p = DetectorParams(subpixel=subpixel)
    for side in range(4):
        img, xy = _drawn_near(side, gap_in_radii * 10.6, 10.6, rng)
        assert _near(detect_all(img, p), xy, 2 * 10.6) == []


@needs_real
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    k=st.integers(0, 24),
    x0=st.integers(0, 200),
    y0=st.integers(0, 200),
    w=st.integers(60, 300),
    h=st.integers(60, 300),
)
def test_every_detection_in_a_crop_lies_inside_it(k, x0, y0, w, h):
    """Any crop of a real frame: each detected circle has a whole pixel between its edge
    and the crop's border, and is a bead the uncropped frame holds (within 1 px)."""
    frame = _real()[k]
    crop = np.ascontiguousarray(frame[y0 : y0 + h, x0 : x0 + w])
    ch, cw = crop.shape
    full = np.array([[d.x, d.y] for d in _full(k)])
    for d in detect_all(crop):
        assert d.radius + 0.5 <= d.x <= cw - 1.5 - d.radius
        assert d.radius + 0.5 <= d.y <= ch - 1.5 - d.radius
        assert np.min(np.hypot(*(full - [d.x + x0, d.y + y0]).T)) <= 1.0


@needs_real
def test_real_beads_near_a_crop_border_are_found_where_trackpy_finds_them():
    """Each bead of five real frames, the frame cropped so that its centre is 10 px (1.4
    radii) from one edge, on each side: we find it wherever trackpy's ``locate`` does,
    within 1 px of where we find it in the whole frame. Before, a bead was found only once
    its centre was 14–18 px from the edge: its blob, fringe included, touched it."""
    ours = theirs = total = 0
    shifts = []
    for k in (0, 6, 12, 18, 24):
        frame = _real()[k]
        for bead in _full(k):
            for side in ("left", "top", "right", "bottom"):
                cut = cut_near(frame, (bead.x, bead.y), side, 10.0)
                if cut is None:
                    continue
                crop, off = cut
                total += 1
                got = _near(detect_all(crop), (bead.x - off[0], bead.y - off[1]), 4.0)
                with warnings.catch_warnings():  # trackpy's own: a crop with no feature left
                    warnings.simplefilter("ignore")
                    loc = trackpy.locate(crop, TRACKPY_DIAMETER, minmass=TRACKPY_MINMASS)
                tp_xy = loc[["x", "y"]].to_numpy() + off
                tp_found = len(tp_xy) > 0 and np.hypot(*(tp_xy - [bead.x, bead.y]).T).min() < 4
                theirs += tp_found
                ours += bool(got)
                assert got or not tp_found, (k, side, bead)
                if got:
                    shifts.append(np.hypot(got[0].x + off[0] - bead.x, got[0].y + off[1] - bead.y))
    assert total >= 80 and ours >= theirs and ours == total
    assert max(shifts) <= 1.0 and np.median(shifts) <= 0.25


_CACHE: dict = {}


def _real():
    if "frames" not in _CACHE:
        trackpy.quiet()
        _CACHE["frames"] = load_frames(FRAMES)[1]
    return _CACHE["frames"]


def _full(k):
    if k not in _CACHE:
        _CACHE[k] = detect_all(_real()[k])
    return _CACHE[k]
