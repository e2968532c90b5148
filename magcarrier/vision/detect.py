"""Particle detector: the paper's pipeline (§3.2, Fig 11) with OpenCV, sub-pixel.

Stages (all on an optional region of interest, or on a window around a
prediction; stages 2–5 at half resolution, which halves the noise and quarters
the work):

1. **greyscale** (``cv2.cvtColor``; uint16 frames are scaled to the 8-bit range);
2. **background normalisation**: the background is the median of a coarse
   (``background_scale``×) downsampled image, upsampled again; the residual is
   ``grey - background`` (it removes uneven illumination and most of the
   meniscus shadows, and makes one threshold valid everywhere);
3. **threshold**: fixed, or automatic ``median ± k·σ`` of the residual, with
   ``σ = 1.4826·MAD`` from the residual's histogram (robust: one small particle
   on a large background does not move it, where Otsu would split the
   background itself); dark, bright, or both polarities (then a 3×3 closing joins
   a rim to the body);
4. **cleaning**: external contours (``cv2.findContours``, holes filled); objects
   smaller than ``min_radius_px`` (debris), larger than ``max_radius_px``, not
   round enough (``min_fill``), or touching the image border (the remains of the
   meniscus shadows) are removed;
5. **circle**: the equivalent-area circle at the contour's centroid
   (``cv2.moments``); with several candidates the one nearest the prediction,
   else the largest;
6. **sub-pixel**: the local background (a plane fitted on an annulus) is
   subtracted, the centre is the |residual|-weighted centroid (iterated), and
   the radius comes from a least-squares fit (``scipy.optimize.leastsq``) of
   the radial profile with a blurred disk, or with a blurred disk-with-rim when
   the plain disk leaves a reduced χ² above 3. A candidate whose refined
   radius or contrast (``min_snr``) is out of range is skipped for the next one.

Speed (``tests/bench/bench_vision.py``): ≈ 0.9 ms per 640×480 frame, ≈ 0.4 ms with a
prediction (the rig loop's case: only the search window and the margin of the sub-pixel patch
are converted to grey and segmented).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import leastsq
from scipy.special import ndtr

from magcarrier.validation import ParameterError, require, require_in_range, require_int
from magcarrier.vision.pixel_calibration import require_point

__all__ = ["Detection", "DetectorParams", "Stages", "detect", "detect_stages", "validate_frame"]

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
_RIM_CHI2 = 3.0  # reduced chi² above which the radial profile is also fitted with a rim
_BIN = 0.25  # radial-profile bin, px
_MAX_TRIES = 3  # candidates refined before giving up


@dataclass(frozen=True)
class DetectorParams:
    """Settings of :func:`detect`.

    Parameters
    ----------
    polarity : {"auto", "dark", "bright"}
        Whether the particle shows darker or brighter than the background
        (``"auto"``: either, including a rim of the other polarity).
    threshold : "auto" or float
        ``"auto"`` for ``median ± k_mad·σ`` of the background residual, or a fixed
        residual threshold in grey levels (8-bit scale, > 0).
    k_mad : float
        Threshold in robust standard deviations of the residual (> 0).
    min_radius_px, max_radius_px : float
        Accepted particle radius, px; anything smaller is debris.
    min_fill : float
        Smallest ratio of contour area to enclosing-circle area, in (0, 1].
    search_radius_px : float
        Half-size of the window searched around a prediction, px.
    background_scale : int
        Downsampling factor of the background estimate (its median window is
        ``5·background_scale`` px; keep it above ~2.5 particle diameters).
    subpixel : bool
        Refine centre and radius to sub-pixel (else the equivalent-area circle).
    min_snr : float
        Smallest body contrast in residual noise σ (rejects faint shadow-edge and
        illumination artefacts), >= 0.
    """

    polarity: str = "auto"
    threshold: str | float = "auto"
    k_mad: float = 6.0
    min_radius_px: float = 4.0
    max_radius_px: float = 40.0
    min_fill: float = 0.4
    search_radius_px: float = 40.0
    background_scale: int = 8
    subpixel: bool = True
    min_snr: float = 8.0

    @classmethod
    def for_particle(
        cls, radius_px: float, tolerance: float = 0.3, **kwargs: object
    ) -> DetectorParams:
        """Settings that accept only radii within ``±tolerance`` of the expected one.

        The background window (``5·background_scale`` px) and the search window
        grow with the particle: at least six radii and five radii.

        Parameters
        ----------
        radius_px : float
            Expected particle radius, px (e.g. ``RenderConfig().radius_px`` or
            ``diameter / 2 / calibration.pixel_size``).
        tolerance : float
            Relative tolerance on the radius, in (0, 0.9).
        **kwargs
            Other fields.
        """
        r = require_in_range("radius_px", radius_px, 1.0, 1e4)
        tol = require_in_range("tolerance", tolerance, 0.0, 0.9, lo_open=True, hi_open=True)
        kwargs.setdefault("background_scale", max(8, min(64, int(np.ceil(1.2 * r)))))
        kwargs.setdefault("search_radius_px", max(40.0, 5.0 * r))
        return cls(min_radius_px=max(r * (1 - tol), 1.0), max_radius_px=r * (1 + tol), **kwargs)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        require(
            self.polarity in ("auto", "dark", "bright"),
            "polarity",
            self.polarity,
            "'auto', 'dark' or 'bright'",
        )
        if isinstance(self.threshold, str):
            require(self.threshold == "auto", "threshold", self.threshold, "'auto' or a number > 0")
        else:
            require_in_range("threshold", self.threshold, 0.0, 255.0, lo_open=True)
        require_in_range("k_mad", self.k_mad, 0.0, 100.0, lo_open=True)
        require_in_range("min_radius_px", self.min_radius_px, 1.0, 1e4)
        require_in_range("max_radius_px", self.max_radius_px, self.min_radius_px, 1e4)
        require_in_range("min_fill", self.min_fill, 0.0, 1.0, lo_open=True)
        require_in_range("search_radius_px", self.search_radius_px, 1.0, 1e5)
        require_int("background_scale", self.background_scale, minimum=1, maximum=64)
        require_in_range("min_snr", self.min_snr, 0.0, 1e4)


@dataclass(frozen=True)
class Detection:
    """A detected particle.

    Parameters
    ----------
    x : float
        Centre column, px (sub-pixel; pixel centres at integers).
    y : float
        Centre row, px.
    radius : float
        Edge radius, px.
    quality : float
        Score in [0, 1]: roundness × contrast-to-noise saturation
        (``fill · min(1, |contrast| / (20 σ))``).
    contrast : float
        Signed residual at the body (negative: darker than background), grey levels.
    noise : float
        Robust residual noise σ of the frame, grey levels.
    """

    x: float
    y: float
    radius: float
    quality: float
    contrast: float
    noise: float

    @property
    def xy(self) -> NDArray[np.float64]:
        """Centre ``(column, row)``, px, shape (2,)."""
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class Stages:
    """Intermediate images of one detection (for Fig 11), all of the searched region.

    ``colour`` (BGR or grey as given) and ``grey`` (uint8) at full resolution;
    ``residual`` (uint8, 128 = background), ``binary`` (thresholded mask) and
    ``cleaned`` (only the kept particle contour, filled) at the segmentation's half
    resolution; ``offset`` = (column, row) of the region's top-left pixel.
    """

    colour: NDArray
    grey: NDArray[np.uint8]
    residual: NDArray[np.uint8]
    binary: NDArray[np.uint8]
    cleaned: NDArray[np.uint8]
    offset: tuple[int, int]


def validate_frame(frame: object) -> NDArray:
    """Check a frame and return it as an ndarray.

    Accepts uint8 or uint16 arrays of shape (H, W), (H, W, 1) or (H, W, 3) (BGR)
    with H, W >= 8. Raises :class:`~magcarrier.validation.ParameterError` (a
    ``ValueError``) for anything else: other dtypes (floats, with or without
    NaN), empty or wrongly shaped arrays.
    """
    if not isinstance(frame, np.ndarray):
        raise ParameterError("frame", type(frame).__name__, "a numpy array")
    if frame.dtype.kind == "f" and frame.size and not np.all(np.isfinite(frame)):
        raise ParameterError("frame", f"{frame.dtype} array with NaN/inf", "uint8 or uint16")
    if frame.dtype not in (np.uint8, np.uint16):
        raise ParameterError("frame", f"array of dtype {frame.dtype}", "uint8 or uint16")
    ok = frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] in (1, 3))
    if not ok or frame.shape[0] < 8 or frame.shape[1] < 8:
        raise ParameterError(
            "frame",
            f"array of shape {frame.shape}",
            "shape (H, W), (H, W, 1) or (H, W, 3), H, W >= 8",
        )
    return frame


def _to_grey(frame: NDArray) -> tuple[NDArray, NDArray[np.uint8], float]:
    """Grey image in the input depth, its 8-bit version and the scale between them."""
    grey = frame[..., 0] if frame.ndim == 3 and frame.shape[2] == 1 else frame
    if grey.ndim == 3:
        grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
    if grey.dtype == np.uint8:
        return grey, grey, 1.0
    peak = max(float(cv2.minMaxLoc(grey)[1]), 1.0)
    scale = 255.0 / peak
    return grey, cv2.convertScaleAbs(grey, alpha=scale), scale


def _robust_stats(res8: NDArray[np.uint8]) -> tuple[float, float]:
    """Median and robust σ (1.4826·MAD) of an 8-bit image, from its histogram."""
    hist = cv2.calcHist([res8], [0], None, [256], [0, 256]).ravel()
    cdf = np.cumsum(hist)
    half = cdf[-1] / 2.0
    med = int(np.searchsorted(cdf, half))
    d = np.arange(256)
    hi = cdf[np.minimum(med + d, 255)]
    lo = np.where(med - d - 1 >= 0, cdf[np.maximum(med - d - 1, 0)], 0.0)
    mad = int(np.searchsorted(hi - lo, half))
    return float(med), max(1.4826 * mad, 1.0)


@dataclass(frozen=True)
class _Segmentation:
    residual: NDArray[np.uint8]
    binary: NDArray[np.uint8]
    contours: tuple
    median: float
    sigma: float


def _segment(grey8: NDArray[np.uint8], p: DetectorParams) -> _Segmentation:
    """Threshold the background-normalised residual at half resolution."""
    h, w = grey8.shape
    w2, h2 = max(w // 2, 4), max(h // 2, 4)
    half = cv2.resize(grey8, (w2, h2), interpolation=cv2.INTER_AREA)
    f = max(p.background_scale // 2, 1)
    sw, sh = max(w2 // f, 3), max(h2 // f, 3)
    small = cv2.resize(half, (sw, sh), interpolation=cv2.INTER_AREA)
    small = cv2.medianBlur(small, 5 if min(sw, sh) >= 5 else 3)
    bg = cv2.resize(small, (w2, h2), interpolation=cv2.INTER_LINEAR)
    res = cv2.addWeighted(half, 1.0, bg, -1.0, 128.0)
    med, sigma = _robust_stats(res[:: 2 if h2 >= 64 else 1])
    thr = p.k_mad * sigma if p.threshold == "auto" else float(p.threshold)
    lo, hi = max(med - thr, 0.0), min(med + thr, 255.0)
    if p.polarity == "dark":
        _, binary = cv2.threshold(res, lo, 255, cv2.THRESH_BINARY_INV)
    elif p.polarity == "bright":
        _, binary = cv2.threshold(res, hi, 255, cv2.THRESH_BINARY)
    else:
        binary = cv2.bitwise_not(cv2.inRange(res, int(np.ceil(lo)), int(np.floor(hi))))
        binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    # noise of a full-resolution pixel is twice that of a 2x2 mean
    return _Segmentation(res, binary, tuple(contours), med, 2.0 * sigma)


def _candidates(
    seg: _Segmentation, p: DetectorParams, offset: tuple[int, int], frame_shape: tuple[int, int]
) -> list[tuple[float, float, float, float, object, bool]]:
    """Kept contours as (x, y, r, fill, contour, touches_window), centre and r in frame px.

    The segmentation is at half resolution: half-resolution pixel ``i`` covers
    frame pixels ``2i`` and ``2i + 1``; ``r`` adds the half pixel that a contour
    through pixel centres misses, so it approximates the outer edge.
    """
    fh, fw = frame_shape
    h, w = seg.binary.shape
    ox, oy = offset
    r_min, r_max = p.min_radius_px / 2.0, p.max_radius_px / 2.0
    min_box = np.pi * r_min**2 * p.min_fill
    out = []
    for c in seg.contours:
        if len(c) < 3:
            continue
        x, y, bw, bh = cv2.boundingRect(c)
        if bw * bh < min_box:
            continue
        gx0, gy0 = 2 * x + ox, 2 * y + oy
        gx1, gy1 = 2 * (x + bw) + ox, 2 * (y + bh) + oy
        if gx0 <= 0 or gy0 <= 0 or gx1 >= fw - 1 or gy1 >= fh - 1:
            continue  # touches the image border: shadows, cut particles
        m = cv2.moments(c)
        if m["m00"] <= 0:
            continue
        cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
        _, r_enc = cv2.minEnclosingCircle(c)
        area = m["m00"] + 0.5 * cv2.arcLength(c, True) + np.pi / 4  # ≈ pixel count
        r = float(np.sqrt(area / np.pi))  # equivalent radius, ≈ outer edge
        if not r_min <= r <= r_max:
            continue
        fill = area / (np.pi * (r_enc + 0.5) ** 2)
        if fill < p.min_fill:
            continue
        window_edge = x <= 0 or y <= 0 or x + bw >= w or y + bh >= h
        out.append((2 * cx + 0.5 + ox, 2 * cy + 0.5 + oy, 2 * r, min(fill, 1.0), c, window_edge))
    return out


def _edge(r: NDArray[np.float64], radius: float, s: float) -> tuple[NDArray, NDArray, NDArray]:
    """Blurred straight edge at ``radius`` (σ ``s``): value and derivatives in radius, s."""
    z = (r - radius) / s
    e = ndtr(-z)  # = erfc(z / √2) / 2
    g = np.exp(-0.5 * z * z) * (_INV_SQRT_2PI / s)
    return e, g, g * z


def _fit_disk(
    r: NDArray[np.float64], prof: NDArray[np.float64], wt: NDArray[np.float64], q0: NDArray
) -> NDArray[np.float64] | None:
    """Fit ``d·E(r; R, s)`` (q = d, R, s) to a radial profile; ``None`` if it fails."""

    def res(q: NDArray) -> NDArray:
        return (q[0] * _edge(r, q[1], abs(q[2]) + 0.1)[0] - prof) * wt

    def jac(q: NDArray) -> NDArray:
        e, g, gz = _edge(r, q[1], abs(q[2]) + 0.1)
        return np.array([e, q[0] * g, q[0] * gz * np.sign(q[2])]) * wt

    q, _, _, _, ier = leastsq(res, q0, Dfun=jac, col_deriv=True, maxfev=100, full_output=True)
    return q if ier in (1, 2, 3, 4) else None


def _fit_rim(
    r: NDArray[np.float64], prof: NDArray[np.float64], wt: NDArray[np.float64], q0: NDArray
) -> NDArray[np.float64] | None:
    """Fit a disk with a rim: ``d_rim·E(r; R) + d_in·E(r; R - w)`` (q = d_rim, d_in, R, w, s)."""

    def parts(q: NDArray) -> tuple:
        s = abs(q[4]) + 0.1
        return _edge(r, q[2], s), _edge(r, q[2] - abs(q[3]), s)

    def res(q: NDArray) -> NDArray:
        (e1, _, _), (e2, _, _) = parts(q)
        return (q[0] * e1 + q[1] * e2 - prof) * wt

    def jac(q: NDArray) -> NDArray:
        (e1, g1, z1), (e2, g2, z2) = parts(q)
        sw, ss = np.sign(q[3]), np.sign(q[4])
        cols = [e1, e2, q[0] * g1 + q[1] * g2, -q[1] * g2 * sw, (q[0] * z1 + q[1] * z2) * ss]
        return np.array(cols) * wt

    q, _, _, _, ier = leastsq(res, q0, Dfun=jac, col_deriv=True, maxfev=100, full_output=True)
    return q if ier in (1, 2, 3, 4) else None


def _refine(
    grey: NDArray, scale: float, x: float, y: float, r0: float, sigma: float
) -> tuple[float, float, float, float] | None:
    """Sub-pixel centre, radius and body contrast from the patch around ``(x, y)``.

    ``r0`` is the enclosing-circle radius (≈ the outer edge), ``sigma`` the
    residual noise (8-bit grey levels).
    """
    h, w = grey.shape
    half = int(np.ceil(r0 + 7))
    u0, u1 = max(0, int(x) - half), min(w, int(x) + half + 2)
    v0, v1 = max(0, int(y) - half), min(h, int(y) + half + 2)
    patch = grey[v0:v1, u0:u1].astype(np.float64) * scale
    uu = np.arange(u0, u1, dtype=np.float64)[None, :]  # broadcast (1, w) and (h, 1)
    vv = np.arange(v0, v1, dtype=np.float64)[:, None]
    du, dv = np.broadcast_arrays(uu - x, vv - y)
    d = np.hypot(du, dv)
    ring = (d >= r0 + 2.5) & (d < r0 + 6.5)
    if np.count_nonzero(ring) < 12:
        return None
    a = np.stack([np.ones(np.count_nonzero(ring)), du[ring], dv[ring]])
    coef = np.linalg.solve(a @ a.T, a @ patch[ring])  # plane fitted to the annulus
    res = patch - (coef[0] + coef[1] * du + coef[2] * dv)
    mag = np.abs(res) - 2.0 * sigma
    np.maximum(mag, 0.0, out=mag)
    cx, cy = x, y
    for _ in range(3):
        wgt = mag * (np.hypot(uu - cx, vv - cy) < r0 + 1.5)
        tot = wgt.sum()
        if tot <= 0:
            return None
        cx, cy = float((wgt * uu).sum() / tot), float((wgt * vv).sum() / tot)
    d = np.hypot(uu - cx, vv - cy)
    sel = d < r0 + 4.5
    dd, yy = d[sel], res[sel]
    idx = (dd * (1.0 / _BIN)).astype(np.intp)
    cnt = np.bincount(idx)
    keep = cnt > 0
    n = cnt[keep].astype(np.float64)
    rr = np.bincount(idx, dd)[keep] / n  # mean radius of each bin's pixels
    prof = np.bincount(idx, yy)[keep] / n
    wt = np.sqrt(n) / sigma  # residuals in units of the bin mean's noise
    inner = rr < 0.5 * r0
    body = float(np.average(prof[inner], weights=n[inner])) if inner.any() else float(prof[0])
    # first half-contrast crossing: a start for the fit that ignores debris touching the blob
    low = np.flatnonzero((np.abs(prof) < 0.5 * abs(body)) & (rr > 0.3 * r0))
    r_half = float(rr[low[0]]) if low.size else r0
    strong = np.flatnonzero(np.abs(prof) >= 0.25 * abs(body))
    r_out = float(rr[strong[-1]]) if strong.size else r0  # outer edge, rim included
    full = rr, prof, wt
    r0 = min(r0, r_half + 1.5)
    # A monotone profile (no rim) from the body level to 0: for a blurred edge the
    # radius is exactly r_a + ∫_{r_a}^∞ p(r) / p_body dr (the edge's derivative is a
    # Gaussian centred on R). Linear in the data: no fit needed.
    norm = prof / body
    zone = rr < r_half + 3.0
    tol = 4.0 / (wt * abs(body)) + 0.05  # 4 σ of a bin, in body units, plus 5 %
    if not np.any(zone & ((norm > 1.0 + tol) | (norm < -tol))):
        r_a = max(0.3 * r_half, r_half - 2.5)  # on the plateau, > 3 blur σ inside
        part = (rr >= r_a) & (rr < r_half + 3.0)
        if np.count_nonzero(part) >= 4:
            x, f = rr[part], norm[part]
            radius = r_a + (x[0] - r_a) * f[0] + float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))
            if 0.5 * r0 <= radius <= 1.5 * r0 + 1:
                return cx, cy, float(radius), body
    within = rr < r0 + 4.5
    rr, prof, wt = rr[within], prof[within], wt[within]
    radius = r0
    q = _fit_disk(rr, prof, wt, np.array([body, r_half, 0.8]))
    chi2 = np.inf
    if q is not None:
        radius = q[1]
        chi2 = float(np.mean(((q[0] * _edge(rr, q[1], abs(q[2]) + 0.1)[0] - prof) * wt) ** 2))
    if chi2 > _RIM_CHI2:  # the plain disk does not explain the profile: a rim?
        rr, prof, wt = (a[full[0] < r_out + 3.5] for a in full)
        band = (rr > r_out - 2.0) & (rr < r_out - 1.0)
        edge = float(np.mean(prof[band])) if band.any() else body
        q5 = _fit_rim(rr, prof, wt, np.array([edge, body - edge, r_out - 0.5, 0.3 * r_out, 0.8]))
        if q5 is not None:
            e1 = _edge(rr, q5[2], abs(q5[4]) + 0.1)[0]
            e2 = _edge(rr, q5[2] - abs(q5[3]), abs(q5[4]) + 0.1)[0]
            sse5 = float(np.sum(((q5[0] * e1 + q5[1] * e2 - prof) * wt) ** 2))
            # the rim model must explain its (larger) domain clearly better than the disk
            if sse5 / rr.size < 0.7 * chi2:
                radius = q5[2]
    if not 0.5 * r0 <= radius <= 1.5 * r0 + 1:
        radius = r0  # the fit went astray: fall back on the enclosing circle
    return cx, cy, float(radius), body


@dataclass(frozen=True)
class _Outcome:
    detection: Detection | None
    seg: _Segmentation
    window: tuple[int, int, int, int]
    grey8: NDArray[np.uint8]  # of the region at ``offset`` that holds the window
    contour: object
    offset: tuple[int, int] = (0, 0)


class _Grey:
    """The frame's grey versions, converted only where needed.

    A BGR uint8 frame searched in a window around a prediction (the tracking loop's case) is
    converted in that window plus the margin the sub-pixel patch needs, not as a whole: the
    same pixel values (the conversion is per pixel), a fraction of the work. Other frames
    (grey: nothing to convert; uint16: the 8-bit scale comes from the whole frame's peak) and
    whole-frame searches use the whole frame.
    """

    def __init__(self, frame: NDArray, margin: int) -> None:
        self.frame = frame
        self.margin = margin
        self.shape = frame.shape[:2]
        self._full: tuple[NDArray, NDArray[np.uint8], float] | None = None
        self._partial = frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3

    def region(
        self, window: tuple[int, int, int, int]
    ) -> tuple[NDArray, NDArray[np.uint8], float, tuple[int, int]]:
        """``(grey, grey8, scale, (x, y))``: grey images of a region holding ``window``
        with its margin, and the region's top-left pixel."""
        fh, fw = self.shape
        m = self.margin
        x0, y0 = max(window[0] - m, 0), max(window[1] - m, 0)
        x1, y1 = min(window[2] + m, fw), min(window[3] + m, fh)
        if self._full is None and self._partial and (x1 - x0) * (y1 - y0) < fh * fw // 2:
            return (*_to_grey(self.frame[y0:y1, x0:x1]), (x0, y0))
        if self._full is None:
            self._full = _to_grey(self.frame)
        return (*self._full, (0, 0))


def _run(
    frame: NDArray,
    p: DetectorParams,
    prediction: ArrayLike | None,
    roi: tuple[int, int, int, int] | None,
) -> _Outcome:
    fh, fw = frame.shape[:2]
    # the sub-pixel patch reaches ceil(r + 7) + 2 px beyond a candidate's centre (_refine)
    grey_of = _Grey(frame, margin=int(np.ceil(p.max_radius_px)) + 10)
    pred = None
    if prediction is not None:
        pred = require_point("prediction", prediction, "px (column, row)")
    if roi is not None:
        require(len(roi) == 4, "roi", roi, "(x, y, w, h)")
        x0, y0, rw, rh = (int(v) for v in roi)
        require(
            rw >= 8 and rh >= 8 and x0 >= 0 and y0 >= 0 and x0 + rw <= fw and y0 + rh <= fh,
            "roi",
            roi,
            f"(x, y, w, h) inside the {fw}x{fh} frame, w, h >= 8",
        )
        windows = [(x0, y0, x0 + rw, y0 + rh)]
    else:
        windows = [(0, 0, fw, fh)]
    if pred is not None:
        s = int(np.ceil(p.search_radius_px))
        bx0, by0, bx1, by1 = windows[0]
        px, py = round(pred[0]), round(pred[1])
        win = (max(bx0, px - s), max(by0, py - s), min(bx1, px + s + 1), min(by1, py + s + 1))
        if win[2] - win[0] >= 16 and win[3] - win[1] >= 16:
            windows.insert(0, win)
    for i, window in enumerate(windows):
        x0, y0, x1, y1 = window
        grey, grey8, scale, (ox, oy) = grey_of.region(window)
        seg = _segment(grey8[y0 - oy : y1 - oy, x0 - ox : x1 - ox], p)
        cands = _candidates(seg, p, (x0, y0), (fh, fw))
        last = i == len(windows) - 1
        if not cands:
            if last:
                return _Outcome(None, seg, window, grey8, None, (ox, oy))
            continue
        if pred is not None:
            cands.sort(key=lambda c: (c[0] - pred[0]) ** 2 + (c[1] - pred[1]) ** 2)
        else:
            cands.sort(key=lambda c: -c[2] * c[3])
        if cands[0][5] and not last:
            continue  # cut by the search window: look at the whole region instead
        break
    for cand in cands[:_MAX_TRIES]:
        cx, cy, r, fill, contour, _ = cand
        if not p.subpixel:
            iy = min(max(int(cy - y0) // 2, 0), seg.residual.shape[0] - 1)
            ix = min(max(int(cx - x0) // 2, 0), seg.residual.shape[1] - 1)
            body = float(seg.residual[iy, ix]) - seg.median
            break
        ref = _refine(grey, scale, cx - ox, cy - oy, r, seg.sigma)
        if (
            ref is not None
            and p.min_radius_px <= ref[2] <= p.max_radius_px
            and abs(ref[3]) >= p.min_snr * seg.sigma
        ):
            cx, cy, r, body = ref[0] + ox, ref[1] + oy, ref[2], ref[3]
            break
    else:
        return _Outcome(None, seg, window, grey8, None, (ox, oy))
    quality = fill * min(1.0, abs(body) / (20.0 * seg.sigma))
    det = Detection(float(cx), float(cy), float(r), float(quality), float(body), seg.sigma)
    return _Outcome(det, seg, window, grey8, contour, (ox, oy))


def detect(
    frame: NDArray,
    params: DetectorParams | None = None,
    *,
    prediction: ArrayLike | None = None,
    roi: tuple[int, int, int, int] | None = None,
    polarity: str | None = None,
) -> Detection | None:
    """Find the particle in one frame.

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W), (H, W, 1) or (H, W, 3)
        Grey or BGR image.
    params : DetectorParams, optional
        Detector settings (defaults work for both polarities and rims).
    prediction : array_like of shape (2,), optional
        Expected centre ``(column, row)``, px: only a window of
        ``params.search_radius_px`` around it is searched first (fast), the
        candidate nearest to it wins; if nothing is found there the whole
        region is searched (re-acquisition).
    roi : tuple of int, optional
        Region of interest ``(x, y, width, height)``, px.
    polarity : {"auto", "dark", "bright"}, optional
        Overrides ``params.polarity``.

    Returns
    -------
    Detection or None
        ``None`` when no particle-like object is found.

    Raises
    ------
    ValueError
        For a frame of the wrong dtype, shape or size, a bad ROI or prediction.

    Examples
    --------
    >>> from magcarrier import detect
    >>> from magcarrier.vision.render import render_frame
    >>> frame, truth = render_frame([0.0, 0.0])  # synthetic frame, particle at the centre
    >>> d = detect(frame)
    >>> bool(abs(d.x - truth.center_px[0]) < 0.5 and abs(d.y - truth.center_px[1]) < 0.5)
    True
    """
    p = _params(params, polarity)
    return _run(validate_frame(frame), p, prediction, roi).detection


def detect_stages(
    frame: NDArray,
    params: DetectorParams | None = None,
    *,
    prediction: ArrayLike | None = None,
    roi: tuple[int, int, int, int] | None = None,
    polarity: str | None = None,
) -> tuple[Detection | None, Stages]:
    """Like :func:`detect`, also returning the intermediate images (Fig 11)."""
    p = _params(params, polarity)
    f = validate_frame(frame)
    out = _run(f, p, prediction, roi)
    x0, y0, x1, y1 = out.window
    cleaned = np.zeros_like(out.seg.binary)
    if out.contour is not None:
        cv2.drawContours(cleaned, [out.contour], -1, 255, thickness=cv2.FILLED)
    stages = Stages(
        colour=f[y0:y1, x0:x1],
        grey=out.grey8[
            y0 - out.offset[1] : y1 - out.offset[1], x0 - out.offset[0] : x1 - out.offset[0]
        ],
        residual=out.seg.residual,
        binary=out.seg.binary,
        cleaned=cleaned,
        offset=(x0, y0),
    )
    return out.detection, stages


def _params(params: DetectorParams | None, polarity: str | None) -> DetectorParams:
    p = params if params is not None else DetectorParams()
    if polarity is not None and polarity != p.polarity:
        p = replace(p, polarity=polarity)
    return p
