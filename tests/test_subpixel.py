"""The detector's compiled sub-pixel loops and fits against numpy / scipy formulations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.vision import _fits as fits
from magcarrier.vision import _subpixel as sp


def _patch(seed: int, h: int = 31, w: int = 29) -> tuple[np.ndarray, int, int]:
    rng = np.random.default_rng(seed)
    return rng.normal(100.0, 10.0, (h, w)), int(rng.integers(0, 400)), int(rng.integers(0, 300))


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=30)
def test_solve3_matches_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(3, 3))
    a = m @ m.T + 0.1 * np.eye(3)
    b = rng.normal(size=3)
    ok, x = fits.solve3(a, b)
    assert ok
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-8, atol=1e-10)


def test_solve3_reports_a_singular_matrix() -> None:
    ok, x = fits.solve3(np.ones((3, 3)), np.ones(3))
    assert not ok and np.all(x == 0)


@given(st.integers(0, 2**31 - 1), st.integers(1, 6))
@settings(max_examples=30)
def test_cholesky_solve_matches_numpy(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(n, n))
    a = m @ m.T + 0.1 * np.eye(n)
    b = rng.normal(size=n)
    ok, x = fits.cholesky_solve(a, b)
    assert ok
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize(
    "a",
    [
        np.ones((3, 3)),  # singular
        np.diag([1.0, -1.0, 1.0]),  # indefinite
        np.array([[1.0, 0.0], [0.0, np.nan]]),
        np.array([[1.0, 0.0], [0.0, np.inf]]),
    ],
    ids=["singular", "indefinite", "nan", "inf"],
)
def test_cholesky_solve_reports_a_matrix_that_is_not_positive_definite(a: np.ndarray) -> None:
    ok, x = fits.cholesky_solve(a, np.ones(a.shape[0]))
    assert not ok and np.all(x == 0)


def test_fit_rim_reports_a_profile_it_cannot_fit() -> None:
    """A NaN in the profile makes the normal equations non-finite: not ok, start returned."""
    r = np.linspace(0.2, 15.0, 60)
    prof = np.zeros(r.size)
    prof[10] = np.nan
    q0 = np.array([-60.0, 30.0, 8.0, 2.0, 0.5])
    ok, got = fits.fit_rim(r, prof, np.full(r.size, 2.0), q0, 6)
    assert not ok
    np.testing.assert_array_equal(got, q0)


@pytest.mark.parametrize("seed", range(5))
def test_annulus_plane_is_the_least_squares_plane_without_outliers(seed: int) -> None:
    patch, u0, v0 = _patch(seed)
    x, y = u0 + 14.3, v0 + 15.7
    patch[2, 14] += 500.0  # an outlier inside the annulus
    uu, vv = np.arange(u0, u0 + patch.shape[1]), np.arange(v0, v0 + patch.shape[0])
    du, dv = np.meshgrid(uu - x, vv - y)
    d2 = du**2 + dv**2
    ring = (d2 >= 8.0**2) & (d2 < 13.0**2)
    a = np.column_stack([np.ones(ring.sum()), du[ring], dv[ring]])
    coef = np.linalg.lstsq(a, patch[ring], rcond=None)[0]
    keep = np.abs(patch[ring] - a @ coef) <= 30.0
    assert not keep.all()
    ref = np.linalg.lstsq(a[keep], patch[ring][keep], rcond=None)[0]
    n, got = sp.annulus_plane(patch, u0, v0, x, y, 8.0, 13.0, 30.0)
    assert n == ring.sum()
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


def test_annulus_plane_refuses_a_thin_annulus() -> None:
    patch, u0, v0 = _patch(0)
    n, _ = sp.annulus_plane(patch, u0, v0, u0 + 14.0, v0 + 15.0, 3.0, 3.05, 30.0)
    assert n < 12


@pytest.mark.parametrize("seed", range(5))
def test_radial_bins_match_bincount(seed: int) -> None:
    res, u0, v0 = _patch(seed)
    cx, cy = u0 + 13.2, v0 + 16.9
    uu, vv = np.arange(u0, u0 + res.shape[1]), np.arange(v0, v0 + res.shape[0])
    ex, ey = np.meshgrid(uu - cx, vv - cy)
    d = np.sqrt(ex * ex + ey * ey)
    sel = d < 11.5
    idx = (d[sel] * (1 / 0.25)).astype(int)
    k = int(11.5 / 0.25) + 1
    cnt, sr, sv = sp.radial_bins(res, u0, v0, cx, cy, 11.5, 0.25)
    np.testing.assert_array_equal(cnt, np.bincount(idx, minlength=k))
    np.testing.assert_allclose(sr, np.bincount(idx, d[sel], minlength=k), rtol=1e-12)
    np.testing.assert_allclose(sv, np.bincount(idx, res[sel], minlength=k), rtol=1e-12)


def test_centroid_of_a_symmetric_blob_is_its_centre() -> None:
    uu, vv = np.meshgrid(np.arange(40.0), np.arange(36.0))
    mag = np.exp(-((uu - 17.25) ** 2 + (vv - 19.5) ** 2) / 8.0)
    ok, cx, cy = sp.centroid(mag, 0, 0, 16.0, 20.0, 12.0, 5)
    assert ok
    assert cx == pytest.approx(17.25, abs=1e-6) and cy == pytest.approx(19.5, abs=1e-6)
    assert not sp.centroid(np.zeros((5, 5)), 0, 0, 2.0, 2.0, 2.0, 1)[0]


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(3, 40), st.integers(0, 2**31 - 1))
@settings(max_examples=40)
def test_kasa_circle_recovers_a_circle(x0: float, y0: float, r: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(-np.pi, np.pi, 16))
    px, py = 300 + x0 + r * np.cos(th), 200 + y0 + r * np.sin(th)
    ok = np.ones(16, bool)
    ok[::5] = False
    px[::5] += 1e3  # masked points must not count
    good, cx, cy = sp.kasa_circle(px, py, ok, 300.0, 200.0)
    assert good
    assert cx == pytest.approx(300 + x0, abs=1e-6) and cy == pytest.approx(200 + y0, abs=1e-6)


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=30)
def test_quadratic_fit_matches_numpy_polyfit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(-2, 2, 9))
    y = rng.normal(size=9)
    w = rng.uniform(0.5, 3.0, 9)
    ok, c2, c1, c0 = fits.quadratic_fit(x, y, w)
    assert ok
    np.testing.assert_allclose([c2, c1, c0], np.polyfit(x, y, 2, w=w), rtol=1e-7, atol=1e-9)


def test_ray_extremes_find_a_ring() -> None:
    """A dark Gaussian ring of radius 15 px: every ray's vertex lies on it."""
    uu, vv = np.meshgrid(np.arange(61.0), np.arange(61.0))
    d = np.hypot(uu - 30.3, vv - 29.8)
    res = -np.exp(-((d - 15.0) ** 2) / 2.0)
    px, py, ok = sp.ray_extremes(res, 0, 0, 30.3, 29.8, -1.0, 12.0, 18.0, 64)
    assert ok.all()
    np.testing.assert_allclose(np.hypot(px - 30.3, py - 29.8), 15.0, atol=0.04)


def test_a_ray_cut_by_the_patch_edge_is_not_used() -> None:
    """The same ring with the patch cut 2 px right of the centre's column + 15: the rays
    that leave the patch are invalid, the others still lie on the ring."""
    uu, vv = np.meshgrid(np.arange(48.0), np.arange(61.0))
    res = -np.exp(-((np.hypot(uu - 30.3, vv - 29.8) - 15.0) ** 2) / 2.0)
    px, py, ok = sp.ray_extremes(res, 0, 0, 30.3, 29.8, -1.0, 12.0, 18.0, 64)
    th = 2 * np.pi * np.arange(64) / 64
    reach = 30.3 + 18.0 * np.cos(th)
    assert not ok[reach > 48 - 3].any() and ok[reach < 48 - 3].all()
    np.testing.assert_allclose(np.hypot(px - 30.3, py - 29.8)[ok], 15.0, atol=0.04)


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=10)
def test_bicubic_is_opencv_cubic_interpolation(seed: int) -> None:
    """Against ``cv2.remap`` with ``INTER_CUBIC`` (the same Keys kernel, a = −0.75) at
    random points at least 1 px (2 px on the far sides) inside a random image."""
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(seed)
    img = rng.normal(0.0, 50.0, (23, 31))
    x = rng.uniform(1.0, 31 - 3.0, 40)
    y = rng.uniform(1.0, 23 - 3.0, 40)
    ref = cv2.remap(img.astype(np.float32), x.astype(np.float32)[None], y.astype(np.float32)[None],
                    cv2.INTER_CUBIC)[0]  # fmt: skip
    ours = np.array([sp.bicubic(img, float(a), float(b)) for a, b in zip(x, y, strict=True)])
    # OpenCV interpolates in single precision: agreement to a few 1e-4 on values of ±50
    np.testing.assert_allclose(ours, ref, atol=1e-2)


@given(
    st.floats(10, 240),
    st.floats(0.3, 40),
    st.integers(8, 120),
    st.integers(8, 120),
    st.integers(1, 3),
    st.integers(0, 2**31 - 1),
)
@settings(max_examples=40)
def test_robust_stats_is_the_median_and_mad_of_the_pixels(
    mu: float, s: float, h: int, w: int, step: int, seed: int
) -> None:
    """Against the definitions on the pixel values themselves (numpy, no histogram)."""
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal(mu, s, (h, w)), 0, 255).astype(np.uint8)
    img[: h // 10] = 255  # a bright band: the median and MAD must not care much
    v = img[::step].ravel().astype(int)
    half = v.size / 2
    med = min(g for g in range(256) if np.count_nonzero(v <= g) >= half)
    mad = min(d for d in range(257) if np.count_nonzero(np.abs(v - med) <= d) >= half)
    assert sp.robust_stats(img, step) == (float(med), max(1.4826 * mad, 1.0))


def _rim(r: np.ndarray, q: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr

    s = abs(q[4]) + 0.1
    return q[0] * ndtr(-(r - q[2]) / s) + q[1] * ndtr(-(r - (q[2] - abs(q[3]))) / s)


@pytest.mark.parametrize("seed", range(6))
def test_fit_rim_agrees_with_scipy_least_squares(seed: int) -> None:
    """Same model, same weighted residuals: the fixed LM steps reach scipy's optimum.

    The cost is within 1 % of scipy's (``method="lm"``, run to convergence from the same
    start) and the outer edge within 0.3 px of the truth. (The model is ill-conditioned
    when the blur approaches the rim width, where a free LM run can drift to degenerate
    rims with the same cost: the radius is the number used, so it is checked on truth.)
    """
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    r = np.linspace(0.2, 15.0, 60)
    q = np.array([-60.0, 30.0, rng.uniform(7, 10), rng.uniform(1.5, 3.0), rng.uniform(0.3, 1.0)])
    prof = _rim(r, q) + rng.normal(0, 1.0, r.size)
    wt = np.full(r.size, 2.0)
    q0 = q * rng.uniform(0.95, 1.05, 5)
    ok, got = fits.fit_rim(r, prof, wt, q0, 12)
    ref = least_squares(lambda p: (_rim(r, p) - prof) * wt, q0, method="lm").x
    assert ok
    assert got[2] == pytest.approx(q[2], abs=0.3)
    cost = np.sum(((_rim(r, got) - prof) * wt) ** 2)
    assert cost <= 1.01 * np.sum(((_rim(r, ref) - prof) * wt) ** 2)


def test_warm_up_compiles_what_the_detector_calls() -> None:
    """In a fresh process: after warm_up, detections of every appearance add no signature."""
    import subprocess
    import sys

    code = """
import numpy as np
from magcarrier.vision import _subpixel as sp, _edges as ed
from magcarrier.vision.detect import detect, detect_all
from magcarrier.vision.render import render_frame
sp.warm_up()
fns = [sp.profile_core, sp.ray_extremes, sp.kasa_circle, sp.robust_stats,
       ed.edge_radius]
before = [len(f.signatures) for f in fns]
assert all(before), before
frame, truth = render_frame([0.0, 0.0])
detect(frame); detect(frame, prediction=truth.center_px + 1.0); detect_all(frame[..., 1])
from magcarrier.vision.detect import DetectorParams
for app in ("ring", "halo", "rim", "dark", "bright"):
    detect_all(frame, DetectorParams(appearance=app))
detect((frame[..., 1].astype(np.uint16) * 200))
after = [len(f.signatures) for f in fns]
assert after == before, (before, after)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]


@given(st.integers(3, 70), st.integers(3, 70), st.integers(0, 2**31 - 1))
@settings(max_examples=30)
def test_the_detector_s_widened_median_equals_the_median(h: int, w: int, seed: int) -> None:
    """Edge replication is medianBlur's own border rule: widening changes no kept pixel."""
    import cv2

    from magcarrier.vision.detect import _MEDIAN_MIN_WIDTH

    img = np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)
    k = 5 if min(h, w) >= 5 else 3
    wide = cv2.copyMakeBorder(img, 0, 0, 0, max(_MEDIAN_MIN_WIDTH - w, 0), cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(cv2.medianBlur(wide, k)[:, :w], cv2.medianBlur(img, k))


_DETECTIONS = """
import json
import numpy as np
from magcarrier.vision.detect import DetectorParams, detect, detect_all
from magcarrier.vision.real_frames import default_frames_dir, load_frames
from magcarrier.vision.render import render_frame

def row(d):
    return None if d is None else [float(d.xy[0]), float(d.xy[1]), float(d.radius), d.appearance]

names, frames = load_frames(default_frames_dir())
rows = [row(detect(f)) for f in frames]
frame, truth = render_frame([0.0, 0.0])
rows.append(row(detect(frame, prediction=truth.center_px + 1.0)))
rows.append(row(detect(frame[..., 1].astype(np.uint16) * 200)))
for app in ("ring", "halo", "rim", "dark", "bright"):
    rows += [row(d) for d in detect_all(frame, DetectorParams(appearance=app))]
print(json.dumps([len(frames), rows]))
"""


def test_the_detector_compiled_and_run_as_python_gives_the_same_detections() -> None:
    """numba's compiled loops and the same functions run by Python (``NUMBA_DISABLE_JIT``,
    as the installed-wheel test runs the rig) give the same detections: the 25 real
    frames, a rendered frame (with a prediction, as uint16, in every appearance)."""
    import contextlib
    import io
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run(
        [sys.executable, "-c", _DETECTIONS], capture_output=True, text=True, env=env, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    n_python, as_python = json.loads(out.stdout)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):  # here: compiled (or loaded from the cache)
        exec(_DETECTIONS, {})
    n, rows = json.loads(printed.getvalue())
    assert n == n_python == 25 and len(rows) == len(as_python) > 25
    for got, want in zip(as_python, rows, strict=True):
        assert (got is None) == (want is None)
        if want is not None:
            assert got[3] == want[3]
            np.testing.assert_allclose(got[:3], want[:3], rtol=1e-9, atol=1e-9)
