"""Particle detector: the paper's pipeline (§3.2, Fig 11) with OpenCV, sub-pixel.

Stages (all on an optional region of interest, or on a window around a
prediction; stages 2–5 at half resolution, which halves the noise and quarters
the work):

1. **greyscale** (``cv2.cvtColor``; uint16 frames are mapped to the 8-bit range between
   their ends without the few most extreme pixels; a frame with impulse noise, isolated
   pixels at its darkest or brightest value in any channel, is replaced by its 3×3 median
   first: with 2 % of the pixels of the shipped real frames set so, every bead is found
   and nothing else, where without it 10 of 30 were found and 23 false ones);
2. **background normalisation**: the background is the median of a coarse
   (``background_scale``×) downsampled image, upsampled again; the residual is
   ``grey - background`` (it removes uneven illumination and most of the
   meniscus shadows, and makes one threshold valid everywhere);
3. **threshold**: fixed, or automatic ``median ± k·σ`` of the residual, with
   ``σ = 1.4826·MAD`` from the residual's histogram (robust: one small particle
   on a large background does not move it, where Otsu would split the
   background itself); dark, bright, or both polarities (then a 3×3 closing joins
   a rim to the body). Where the noise is high enough to break a particle of the least
   accepted contrast into specks, the residual smoothed at a particle's scale (Gaussian,
   σ = 2 px: a matched filter) is thresholded too, and its blobs that no blob of the
   residual accounts for become candidates after the residual's (on ten shipped real
   frames with white noise of σ 30 grey levels per pixel: 50 of 50 beads found, where
   the residual alone found 19);
4. **cleaning**: external contours (``cv2.findContours``, holes filled); objects
   smaller than ``min_radius_px`` (debris), larger than ``max_radius_px`` (with
   sub-pixel refinement 2.5× that, as the blob holds a defocused bead's fringe: the
   refined radius must then be in range), or not round enough (``min_fill``) are
   removed; a blob touching the image border (a meniscus shadow's remains, a cut
   particle, or a bead whose fringe reaches the border) is kept, and without a
   prediction refined after the others;
5. **circle**: the equivalent-area circle at the contour's centroid
   (``cv2.moments``); with several candidates the one nearest the prediction,
   else the largest;
6. **sub-pixel**: the local background (a plane fitted on an annulus) is
   subtracted, the centre is the ``|residual|``-weighted centroid (iterated), and
   the radius comes from the radial profile (0.25 px bins), measured at the edge
   that is the particle's physical edge for its appearance (:data:`APPEARANCES`,
   option ``appearance``; ``"auto"`` reads it from the profile): a disk's
   blurred edge (integral of the normalised profile, exact for a Gaussian blur),
   a ring's or rim's outer edge (its half crossing when sharp, else a few
   Gauss–Newton steps of a blurred disk-with-rim model started there), or a
   defocused bead's halo (midway between the core's zero crossing and the
   fringe's minimum). A candidate whose refined radius or contrast (``min_snr``)
   is out of range, or whose refined circle does not lie in the frame with a whole
   pixel to spare (a cut particle), is skipped for the next one. A bead is therefore
   found from about 1.3 radii from the border (trackpy's ``locate``: 1 radius), where a
   rule on the blob lost a fringed bead until 2–2.5 radii.

:func:`detect` returns one particle (nearest the prediction, else the largest round
candidate); :func:`detect_all` returns every particle-like candidate with a quality score.

Speed (``tests/bench/bench_vision.py``, side by side with trackpy): the cost does not
depend on the frame's source. Foreign frames were up to 5× slower for three reasons,
each removed: (1) the background's coarse image of a 500-px frame is 62 px wide, and
``cv2.medianBlur`` (5×5, uint8) is vectorised only from about 68 columns — below that it
was ≈ 15× slower per pixel (1 ms for a 62×62 image), so the coarse image is widened by
edge replication first; (2) a non-integer ``INTER_AREA`` factor (250 → 62 px) is ≈ 5×
slower than an integer one, so every resampling is by integer factors; (3) a halo's or
ring's refinement (fringe centre, disk-with-rim fit, profile fits) was a few
hundred numpy calls on arrays of tens of elements; the sub-pixel stage's loops and the
edge reading are compiled (:mod:`magcarrier.vision._subpixel`,
:mod:`magcarrier.vision._edges`; numba, cached on disk, loaded by
:meth:`~magcarrier.vision.tracker.ParticleFollower.warm_up`). Only the search window and
the margin of the sub-pixel patch are converted to grey and segmented when a prediction
is given.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import ParameterError, require, require_in_range, require_int
from magcarrier.vision import _edges, _subpixel
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "APPEARANCES",
    "Detection",
    "DetectorParams",
    "Stages",
    "detect",
    "detect_all",
    "detect_stages",
    "validate_frame",
]

APPEARANCES = ("auto", "dark", "bright", "ring", "halo", "rim")
"""Values of :attr:`DetectorParams.appearance` and the edge measured for each.

``"dark"`` / ``"bright"``: an opaque (absorbing) or a bright disk; the radius is the edge of
the blurred disk (where the profile falls to half the body level, refined by the integral
of the normalised profile — exact for a Gaussian-blurred edge). ``"ring"``: a core with a
band at the periphery that belongs to the particle (an in-focus transparent bead's dark
edge zone, or a rim): the radius is the band's **outer** edge (trackpy's
``draw_features_brightfield`` model, our renderer's rims). ``"halo"``: a core with a broad,
blurred fringe of the other polarity *around* it (a slightly defocused transparent bead,
like the shared real brightfield frames): the core's zero crossing lies inside the
physical edge and the fringe's minimum outside it, and the radius is taken midway between
them (``auto`` calls a ring a halo when the core's edge is blurred by more than
:data:`~magcarrier.vision._edges.HALO_BLUR_PX` σ). ``"rim"``: only a band, the body at the background level: the
band's outer edge. ``"auto"``: decided per candidate.
"""

_BIN = 0.25  # radial-profile bin, px
_RAYS = 64  # rays along which a halo's fringe is sampled (:func:`_band_centre`)
_IMPULSE_FRACTION = 5e-4
"""Share of isolated values at a frame's darkest or brightest above which it is median-filtered."""
_SMOOTH_PX = 1.0
"""Gaussian σ of the smoothed residual's second threshold, half-resolution px (2 px)."""
_BORDER_PX = 1.0
"""Fewest whole pixels between a detected particle's edge and the image border, px."""
_MAX_TRIES = 3  # candidates refined before giving up (re-acquiring: max_candidates)
_REFINED_MIN_FRACTION = 0.4
"""Smallest refined radius, as a fraction of the candidate's segmented one (:func:`_refine`):
the segmented blob holds all that differs from the background, a defocused bead's fringe
included, so it may be up to ``1 / 0.4`` times the particle's radius."""
_MEDIAN_MIN_WIDTH = 72  # cv2.medianBlur (5x5, uint8) is vectorised only from ~68 columns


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
        Smallest contrast (body, or rim for a rim-only particle) in units of the
        residual's noise at a particle's scale (the σ of its 4×4-pixel means: about the
        per-pixel σ of a textured background, a quarter of it for white sensor noise,
        which a particle's mean contrast averages out; never below 2.97 grey levels); it
        rejects faint shadow-edge and illumination artefacts, >= 0.
    appearance : {"auto", "dark", "bright", "ring", "halo", "rim"}
        How the particle looks, which decides the edge that is measured (see
        :data:`APPEARANCES`); ``"auto"`` decides per candidate from its radial profile.
    max_candidates : int
        Most candidates refined per frame by :func:`detect_all` (the roundest, largest
        first), and by :func:`detect` when it re-acquires a particle its prediction's
        window did not hold (nearest the prediction first; at least 3), >= 1.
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
    appearance: str = "auto"
    max_candidates: int = 64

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
        require(
            self.appearance in APPEARANCES,
            "appearance",
            self.appearance,
            "one of " + ", ".join(repr(a) for a in APPEARANCES),
        )
        require_int("max_candidates", self.max_candidates, minimum=1, maximum=10_000)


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
    appearance : {"disk", "ring", "halo", "rim"}
        The appearance the radius was measured for (see :data:`APPEARANCES`).
    """

    x: float
    y: float
    radius: float
    quality: float
    contrast: float
    noise: float
    appearance: str = "disk"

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


_DEFAULT_PARAMS = DetectorParams()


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


_HOT_PIXELS = 8
"""Pixels at either end of a deeper-than-8-bit frame's range that do not set its 8-bit
scale: hot or dead pixels (a particle covers more)."""


def _to_grey(frame: NDArray) -> tuple[NDArray, NDArray[np.uint8], float]:
    """Grey image in the input depth, its 8-bit version and the scale between them.

    A uint16 frame is mapped to 8 bits between its ``(_HOT_PIXELS + 1)``-th smallest and
    largest values (beyond them: 0 and 255): neither a few hot pixels nor a bright offset
    (a camera's black level) squeezes the particle's contrast into a few grey levels. The
    scale multiplies the input's grey levels into 8-bit ones; the sub-pixel stage subtracts
    a fitted local background, so the offset does not enter it.

    A frame with impulse (salt-and-pepper) noise — more than :data:`_IMPULSE_FRACTION` of
    its pixels at its darkest or brightest value and off the median of their 3×3
    neighbourhood by a quarter of its range — is replaced by its 3×3 median first: the
    half-resolution binning would spread each impulse into a speck that breaks a particle's
    blob or looks like a rim. Saturated areas are not isolated, and do not count; white
    noise strong enough to clip (σ above about a seventh of the range) counts, and is then
    filtered too. The check is made on what is converted (a window and its margin in the
    tracking loop), on every colour channel, before the conversion to grey.
    """
    grey = _without_impulses(frame)
    grey = grey[..., 0] if grey.ndim == 3 and grey.shape[2] == 1 else grey
    if grey.ndim == 3:
        grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
    if grey.dtype == np.uint8:
        return grey, grey, 1.0
    flat = grey.ravel()
    k = min(_HOT_PIXELS, (flat.size - 1) // 2)
    lo, hi = np.partition(flat, (k, flat.size - 1 - k))[[k, flat.size - 1 - k]]
    scale = 255.0 / max(float(hi) - float(lo), 1.0)
    grey8 = cv2.convertScaleAbs(cv2.subtract(grey, float(lo)), alpha=scale)
    return grey, grey8, scale


def _without_impulses(frame: NDArray) -> NDArray:
    """``frame`` (uint8 or uint16, shape (H, W) or (H, W, C)), or its 3×3 median (per
    channel) where it holds impulse noise (see :func:`_to_grey`). The ends are the frame's
    own darkest and brightest values over every channel, so 12-bit data in a uint16 frame
    is judged on its own range, and an impulse in one colour channel counts."""
    flat = frame.reshape(frame.shape[0], -1)  # rows of every channel's values (a view)
    if flat.strides[1] != flat.itemsize:  # a channel of a colour frame: copied once
        flat = np.ascontiguousarray(flat)
    lo, hi = cv2.minMaxLoc(flat)[:2]
    if hi - lo < 4:
        return frame
    # the usual case, few values at either end, seen on every fourth row first (impulses
    # are spread over the frame: the rows hold their share of them)
    rows = flat[::4]
    if (
        rows.size - cv2.countNonZero(cv2.inRange(rows, lo + 1, hi - 1))
        <= _IMPULSE_FRACTION * rows.size
    ):
        return frame
    limit = _IMPULSE_FRACTION * flat.size
    inner = cv2.inRange(flat, lo + 1, hi - 1)
    if flat.size - cv2.countNonZero(inner) <= limit:
        return frame
    med = cv2.medianBlur(np.ascontiguousarray(frame), 3)
    off = cv2.compare(cv2.absdiff(flat, med.reshape(flat.shape)), (hi - lo) / 4.0, cv2.CMP_GE)
    isolated = cv2.countNonZero(cv2.bitwise_and(cv2.bitwise_not(inner), off))
    return med.reshape(frame.shape) if isolated > limit else frame


@dataclass(frozen=True)
class _Segmentation:
    residual: NDArray[np.uint8]
    binary: NDArray[np.uint8]
    contours: tuple
    median: float
    sigma: float
    smooth_contours: tuple = ()  # of the smoothed residual (threshold "auto" only)

    @cached_property
    def contrast_sigma(self) -> float:
        """The noise a refined candidate's contrast is judged against (:func:`_contrast_sigma`);
        computed only when a candidate is refined."""
        return _contrast_sigma(self.residual, self.sigma)


def _segment(grey8: NDArray[np.uint8], p: DetectorParams) -> _Segmentation:
    """Threshold the background-normalised residual at half resolution.

    Every resampling is by an integer factor (OpenCV's fast paths; a non-integer
    ``INTER_AREA`` is ≈ 5× slower): the half-resolution image bins 2×2 pixels (an odd
    last row or column is dropped), and the background bins ``f×f`` of it after
    replicating the edge up to a multiple of ``f`` (by repeated 2×2 binning while ``f``
    is even: the f×f mean to within the uint8 rounding of each stage, ±1 grey
    level, faster). The coarse image is widened (edge
    replicated, which is the median filter's own border rule) to at least
    :data:`_MEDIAN_MIN_WIDTH` columns, below which ``cv2.medianBlur`` takes a scalar
    path ≈ 15× slower per pixel; the median of the original columns is unchanged.
    """
    h, w = grey8.shape
    w2, h2 = max(w // 2, 4), max(h // 2, 4)
    if 2 * w2 <= w and 2 * h2 <= h:
        half = cv2.resize(grey8[: 2 * h2, : 2 * w2], (w2, h2), interpolation=cv2.INTER_AREA)
    else:  # a window narrower than 8 px: upsampled, as before
        half = cv2.resize(grey8, (w2, h2), interpolation=cv2.INTER_AREA)
    f = max(p.background_scale // 2, 1)
    sw, sh = -(-w2 // f), -(-h2 // f)
    small = half
    if f > 1:
        small = cv2.copyMakeBorder(half, 0, sh * f - h2, 0, sw * f - w2, cv2.BORDER_REPLICATE)
        g = f
        while g % 2 == 0:  # 2×2 means, OpenCV's fastest path (rounded to uint8 each time)
            g //= 2
            small = cv2.resize(
                small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA
            )
        if g > 1:
            small = cv2.resize(small, (sw, sh), interpolation=cv2.INTER_AREA)
    k = 5 if min(sw, sh) >= 5 else 3
    wide = cv2.copyMakeBorder(small, 0, 0, 0, max(_MEDIAN_MIN_WIDTH - sw, 0), cv2.BORDER_REPLICATE)
    small = cv2.medianBlur(wide, k)[:, :sw]
    if f > 1:
        bg = cv2.resize(small, (sw * f, sh * f), interpolation=cv2.INTER_LINEAR)[:h2, :w2]
    else:
        bg = small
    res = cv2.addWeighted(half, 1.0, bg, -1.0, 128.0)
    # median and 1.4826·MAD of the residual, from its histogram: robust, one small
    # particle on a large background does not move it (where Otsu would split the
    # background itself)
    step = 2 if h2 >= 64 else 1
    med, sigma = _subpixel.robust_stats(res, step)
    thr = p.k_mad * sigma if p.threshold == "auto" else float(p.threshold)
    binary = _threshold(res, med, thr, p.polarity)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    smooth_contours: tuple = ()
    if p.threshold == "auto" and (p.k_mad + 2.0) * sigma > p.min_snr * _CONTRAST_SIGMA_MIN:
        # white noise of a few tens of grey levels breaks a bead's blob into specks smaller
        # than the smallest particle; the residual smoothed at a particle's scale (a
        # matched filter) keeps it whole: its blobs are candidates too, where no blob of
        # the residual is one (:func:`_candidates`). Only where a particle of the least
        # contrast accepted (``min_snr`` times the least noise) lies within 2σ of the
        # threshold, so that noise can break its blob: not in a clean frame
        smooth = cv2.GaussianBlur(res, (0, 0), _SMOOTH_PX)
        med_s, sigma_s = _subpixel.robust_stats(smooth, step)
        more = _threshold(smooth, med_s, p.k_mad * sigma_s, p.polarity)
        smooth_contours = cv2.findContours(more, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0]
    # noise of a full-resolution pixel is twice that of a 2x2 mean
    return _Segmentation(res, binary, tuple(contours), med, 2.0 * sigma, tuple(smooth_contours))


def _threshold(res: NDArray[np.uint8], med: float, thr: float, polarity: str) -> NDArray[np.uint8]:
    """Pixels of ``res`` beyond ``med ± thr`` on the side(s) of ``polarity``: 255, else 0
    (both sides: then a 3×3 closing joins a rim to its body)."""
    lo, hi = max(med - thr, 0.0), min(med + thr, 255.0)
    if polarity == "dark":
        return cv2.threshold(res, lo, 255, cv2.THRESH_BINARY_INV)[1]
    if polarity == "bright":
        return cv2.threshold(res, hi, 255, cv2.THRESH_BINARY)[1]
    binary = cv2.bitwise_not(cv2.inRange(res, int(np.ceil(lo)), int(np.floor(hi))))
    return cv2.morphologyEx(binary, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))


_CONTRAST_SIGMA_MIN = 2.0 * 1.4826
"""Least noise a contrast is judged against, grey levels (see :func:`_contrast_sigma`)."""


def _contrast_sigma(res: NDArray[np.uint8], sigma: float) -> float:
    """The noise a particle's contrast is judged against (``min_snr``), grey levels.

    The robust σ of the residual's 4×4-pixel means (2×2 means of the half-resolution
    residual ``res``; ``sigma`` is the per-pixel σ): the fluctuation of a mean over a
    small particle's area. A background whose fluctuations are coarser than that (uneven
    illumination, texture, out-of-focus debris) passes whole into a particle's mean
    contrast, and this is about its per-pixel σ; white sensor noise averages out over the
    particle, and this is a quarter of its per-pixel σ. It is never below
    :data:`_CONTRAST_SIGMA_MIN`, the per-pixel σ of a residual whose MAD is one grey level
    at half resolution: the 8-bit residual resolves nothing finer, and the faint edges of
    meniscus shadows, a dozen grey levels deep, stay rejected. A residual too small to bin
    again keeps the per-pixel ``sigma``.
    """
    h, w = res.shape
    if h < 16 or w < 16:
        return sigma
    quarter = cv2.resize(
        res[: h - h % 2, : w - w % 2], (w // 2, h // 2), interpolation=cv2.INTER_AREA
    )
    return max(_subpixel.robust_stats(quarter, 1 if h < 128 else 2)[1], _CONTRAST_SIGMA_MIN)


def _min_box(p: DetectorParams) -> float:
    """Smallest bounding box of a particle's blob at half resolution, px².

    A blob's pixel count is at most its bounding box's area, so a box smaller than the
    smallest accepted disk cannot hold a particle (most debris ends here, before moments).
    """
    return float(np.pi * (p.min_radius_px / 2.0) ** 2)


class _Candidate(NamedTuple):
    """A kept contour: centre and equivalent radius in frame px, and where it lies."""

    x: float
    y: float
    r: float
    fill: float
    contour: object
    window_edge: bool  # touches the searched window's edge (it may be cut by the window)
    frame_edge: bool  # touches the image border (a shadow, a cut particle, or a fringe)
    smoothed: bool = False  # a blob of the smoothed residual only


def _candidates(
    seg: _Segmentation,
    p: DetectorParams,
    offset: tuple[int, int],
    frame_shape: tuple[int, int],
    inner: tuple[bool, bool, bool, bool] = (True, True, True, True),
) -> list[_Candidate]:
    """Kept contours, centre and r in frame px.

    The segmentation is at half resolution: half-resolution pixel ``i`` covers
    frame pixels ``2i`` and ``2i + 1``; ``r`` adds the half pixel that a contour
    through pixel centres misses, so it approximates the outer edge. A contour that
    touches the image border is kept, flagged: the blob holds a bead's fringe, which
    reaches the border well before the bead does; whether the bead itself lies in the
    frame is decided on its refined circle (:func:`_detection`). The smoothed residual's
    blobs follow the residual's, each unless a candidate of the residual lies within
    the larger of their radii (the same particle).
    """
    h, w = seg.binary.shape
    ctx = (p, offset, frame_shape, (h, w), inner)
    out = [k for k in (_candidate(c, *ctx) for c in seg.contours) if k is not None]
    raw = list(out)
    for c in seg.smooth_contours:
        k = _candidate(c, *ctx)
        if k is not None and all(np.hypot(k.x - o.x, k.y - o.y) >= max(k.r, o.r) for o in raw):
            out.append(k._replace(smoothed=True))
    return out


def _candidate(
    c: NDArray,
    p: DetectorParams,
    offset: tuple[int, int],
    frame_shape: tuple[int, int],
    shape: tuple[int, int],
    inner: tuple[bool, bool, bool, bool],
) -> _Candidate | None:
    """One contour of a ``shape`` (rows, columns) half-resolution window at ``offset`` as a
    candidate, or None when it cannot be a particle (too small, too large, not round).
    ``inner`` says which window sides (left, top, right, bottom) lie inside the searched
    region: only a blob touching one of those is ``window_edge`` (cut by the window)."""
    if len(c) < 3:
        return None
    x, y, bw, bh = cv2.boundingRect(c)
    if bw * bh < _min_box(p):
        return None
    # with sub-pixel refinement the accepted radius range applies to the refined radius,
    # and a blob may be as large as the largest one that refines into the range
    grow = 1.0 / _REFINED_MIN_FRACTION if p.subpixel else 1.0
    r_min, r_max = p.min_radius_px / 2.0, grow * p.max_radius_px / 2.0
    (fh, fw), (h, w), (ox, oy) = frame_shape, shape, offset
    gx0, gy0 = 2 * x + ox, 2 * y + oy
    gx1, gy1 = 2 * (x + bw) + ox, 2 * (y + bh) + oy
    frame_edge = gx0 <= 0 or gy0 <= 0 or gx1 >= fw - 1 or gy1 >= fh - 1
    m = cv2.moments(c)
    if m["m00"] <= 0:
        return None
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    _, r_enc = cv2.minEnclosingCircle(c)
    area = m["m00"] + 0.5 * cv2.arcLength(c, True) + np.pi / 4  # ≈ pixel count
    r = float(np.sqrt(area / np.pi))  # equivalent radius, ≈ outer edge
    if not r_min <= r <= r_max:
        return None
    fill = area / (np.pi * (r_enc + 0.5) ** 2)
    if fill < p.min_fill:
        return None
    window_edge = (
        (inner[0] and x <= 0)
        or (inner[1] and y <= 0)
        or (inner[2] and x + bw >= w)
        or (inner[3] and y + bh >= h)
    )
    x_f, y_f = 2 * cx + 0.5 + ox, 2 * cy + 0.5 + oy
    return _Candidate(x_f, y_f, 2 * r, min(fill, 1.0), c, window_edge, frame_edge)


def _profile(
    grey: NDArray, scale: float, x: float, y: float, r0: float, sigma: float
) -> tuple | None:
    """Sub-pixel centre and the background-subtracted radial profile around ``(x, y)``.

    ``r0`` is the candidate's segmented radius (≈ the outer edge of everything that differs
    from the background), ``sigma`` the residual noise (8-bit grey levels). A plane fitted
    to the annulus ``r0 + 2.5 <= d < r0 + 6.5`` (pixels off it by more than 3σ, a neighbour
    or debris, dropped) is the local background; the centre is the |residual|-weighted
    centroid (weights ``|res| - 2σ`` within ``r0 + 1.5``, three iterations). Returns
    ``(cx, cy, rr, prof, wt, n, (res, u0, v0))``: bin radii (px), mean residuals, weights
    (1 / noise of the bin mean) and pixel counts, out to ``r0 + 4.5`` px, and the patch's
    residual with the column and row of its first pixel. The loops over the patch are
    compiled (:mod:`magcarrier.vision._subpixel`).
    """
    h, w = grey.shape
    half = int(np.ceil(r0 + 7))
    u0, u1 = max(0, int(x) - half), min(w, int(x) + half + 2)
    v0, v1 = max(0, int(y) - half), min(h, int(y) + half + 2)
    ok, cx, cy, res, rr, prof, wt, n = _subpixel.profile_core(
        grey[v0:v1, u0:u1], scale, u0, v0, x, y, r0, sigma, _BIN
    )
    if not ok:
        return None
    return (cx, cy, rr, prof, wt, n, (res, u0, v0))


def _band_centre(
    res: NDArray,
    u0: int,
    v0: int,
    cx: float,
    cy: float,
    sign: float,
    band: tuple[float, float],
    rays: int = _RAYS,
) -> tuple[float, float, int]:
    """Centre of a fringe: a circle fitted to its extreme along each of ``rays`` rays.

    On each ray the band's ``sign``-side extreme (samples every 0.25 px between
    ``band[0]`` and ``band[1]``, cubic interpolation, parabolic vertex:
    :func:`~magcarrier.vision._subpixel.ray_extremes`) gives one point of the fringe; an
    algebraic (Kåsa) least-squares circle through them gives the centre (two passes, the
    second about the first's centre; at least 8 rays, a move under half the band's inner
    radius). Geometric, so a fringe darker on one side does not pull it (a weighted
    centroid would). Returns the centre (px) and the passes made (0: the centre is
    ``(cx, cy)`` unchanged).

    On the shipped real frames shifted by known sub-pixel amounts (cubic spline), the
    centres follow the shift to 0.027 px (median; 0.094 px at most), where 24 angular
    sectors of 0.5 px radial bins followed it to 0.13 px (0.37 px at most): a bin then
    held one or two pixels. trackpy's ``locate_brightfield_ring``, which samples rays
    too: 0.016 px (0.12 px at most).
    """
    lo, hi = band
    hi = max(hi, lo + 0.75)
    passes = 0
    for _ in range(2):
        px, py, ok = _subpixel.ray_extremes(res, u0, v0, cx, cy, sign, lo, hi, rays)
        if np.count_nonzero(ok) < 8:
            break
        good, nx, ny = _subpixel.kasa_circle(px, py, ok, cx, cy)
        if not good or not (np.isfinite(nx) and np.isfinite(ny)):
            break
        if np.hypot(nx - cx, ny - cy) > 0.5 * lo:
            break
        cx, cy = float(nx), float(ny)
        passes += 1
    return cx, cy, passes


def _edge_radius(
    rr: NDArray, prof: NDArray, wt: NDArray, n: NDArray, r0: float, appearance: str
) -> tuple[float, float, str, float, tuple[float, float]] | None:
    """Radius (px), contrast, appearance, and the sign and radial span of the edge band.

    The radius is the particle's edge, measured per appearance (see the module notes;
    compiled in :func:`magcarrier.vision._edges.edge_radius`):

    * ``"dark"`` / ``"bright"`` disk: the edge of the blurred disk (integral of the
      normalised profile, no fit);
    * ``"ring"`` (a core with a band of the other, or a stronger, level at the periphery,
      the band being the particle's own edge zone) and ``"rim"`` (the band alone): the
      band's outer edge, from a least-squares fit of a blurred disk-with-rim;
    * ``"halo"`` (a core with a broad, blurred fringe of the other polarity around it: a
      defocused transparent bead): midway between the core's zero crossing (inside the
      edge) and the fringe's minimum (outside it).
    """
    ok, radius, contrast, kind, b_sign, lo, hi = _edges.edge_radius(
        rr, prof, wt, n, r0, _APPEARANCE_CODES[appearance]
    )
    if not ok:
        return None
    return radius, contrast, _KIND_NAMES[kind], b_sign, (lo, hi)


_APPEARANCE_CODES = {
    "auto": _edges.AUTO,
    "dark": _edges.DARK,
    "bright": _edges.BRIGHT,
    "ring": _edges.RING,
    "halo": _edges.HALO,
    "rim": _edges.RIM,
}
_KIND_NAMES = {_edges.DISK: "disk", _edges.RING: "ring", _edges.HALO: "halo", _edges.RIM: "rim"}


def _refine(
    grey: NDArray,
    scale: float,
    x: float,
    y: float,
    r0: float,
    sigma: float,
    appearance: str = "auto",
) -> tuple[float, float, float, float, str] | None:
    """Sub-pixel centre, radius, body contrast and appearance of the candidate at ``(x, y)``."""
    prof = _profile(grey, scale, x, y, r0, sigma)
    if prof is None:
        return None
    cx, cy, rr, pr, wt, n, (res, u0, v0) = prof
    out = _edge_radius(rr, pr, wt, n, r0, appearance)
    if out is None:
        return None
    if out[2] == "halo":
        # the outline of a defocused bead is its fringe, whose centre can differ from the
        # core's (the bright focal spot need not be concentric with it): the centre is the
        # fringe's; the radius stays the one measured about the core (each profile
        # feature about its own centre). A fringe the image border cuts may leave too few
        # rays to fit: the core's centre would then stand for the fringe's, which can
        # be a pixel or two away, so such a bead is not reported
        cx, cy, passes = _band_centre(res, u0, v0, cx, cy, out[3], out[4])
        h, w = res.shape
        patch = (u0 - 0.5, v0 - 0.5, u0 + w - 0.5, v0 + h - 0.5)
        if passes == 0 and not _circle_within(cx, cy, out[4][1], patch):
            return None
    radius, body, kind = out[:3]
    if not _REFINED_MIN_FRACTION * r0 <= radius <= 1.5 * r0 + 1:
        return None
    return cx, cy, float(radius), body, kind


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
    (grey: nothing to convert; uint16: the 8-bit scale comes from the whole frame's range) and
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


def _windows(
    shape: tuple[int, int],
    p: DetectorParams,
    pred: NDArray[np.float64] | None,
    roi: tuple[int, int, int, int] | None,
) -> list[tuple[int, int, int, int]]:
    """Searched windows ``(x0, y0, x1, y1)``: the prediction's window first, then the region."""
    fh, fw = shape
    if roi is not None:
        require(len(roi) == 4, "roi", roi, "(x, y, w, h)")
        x0, y0, rw, rh = (require_int("roi", v, minimum=0) for v in roi)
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
    return windows


@dataclass(frozen=True)
class _Search:
    """One window's segmentation, its candidates and the grey region they are refined in."""

    seg: _Segmentation
    cands: list[_Candidate]
    window: tuple[int, int, int, int]
    grey: NDArray
    grey8: NDArray[np.uint8]
    scale: float
    offset: tuple[int, int]
    frame_shape: tuple[int, int]


def _search(
    grey_of: _Grey,
    window: tuple[int, int, int, int],
    p: DetectorParams,
    region: tuple[int, int, int, int],
) -> _Search:
    """Segment ``window`` (``(x0, y0, x1, y1)``, px) of the searched ``region`` (the ROI or
    the whole frame) and list its candidates."""
    x0, y0, x1, y1 = window
    grey, grey8, scale, (ox, oy) = grey_of.region(window)
    seg = _segment(grey8[y0 - oy : y1 - oy, x0 - ox : x1 - ox], p)
    # sides of the window inside the region: a blob there may be cut by the window alone
    inner = (x0 > region[0], y0 > region[1], x1 < region[2], y1 < region[3])
    cands = _candidates(seg, p, (x0, y0), grey_of.shape, inner)
    return _Search(seg, cands, window, grey, grey8, scale, (ox, oy), grey_of.shape)


def _circle_within(cx: float, cy: float, r: float, box: tuple[float, ...]) -> bool:
    """Whether the circle of centre ``(cx, cy)`` and radius ``r`` lies in
    ``box = (x_lo, y_lo, x_hi, y_hi)``, all px."""
    return bool(box[0] <= cx - r and cx + r <= box[2] and box[1] <= cy - r and cy + r <= box[3])


def _inside(cx: float, cy: float, r: float, frame_shape: tuple[int, int]) -> bool:
    """Whether the circle lies in the frame with at least one whole pixel outside it.

    Pixel centres are at 0 … W − 1, so the image spans −0.5 … W − 0.5: a particle whose
    edge is nearer the border than :data:`_BORDER_PX` is cut, or too near to measure.
    """
    fh, fw = frame_shape
    return _circle_within(cx, cy, r + _BORDER_PX, (-0.5, -0.5, fw - 0.5, fh - 0.5))


def _largest_first(c: _Candidate) -> tuple[bool, bool, float]:
    """Sort key: candidates inside the frame first, the residual's before the smoothed
    residual's (which a small piece of debris spreads over a particle's size), then the
    largest and roundest."""
    return (c.frame_edge, c.smoothed, -c.r * c.fill)


def _detection(sr: _Search, cand: _Candidate, p: DetectorParams) -> Detection | None:
    """Refine one candidate; ``None`` if its radius or contrast is out of range, or its
    refined circle is not inside the frame (:func:`_inside`)."""
    cx, cy, r, fill = cand.x, cand.y, cand.r, cand.fill
    seg, (ox, oy) = sr.seg, sr.offset
    if not p.subpixel:
        if cand.frame_edge:
            return None  # the equivalent circle of a cut blob says nothing of the particle
        x0, y0 = sr.window[:2]
        iy = min(max(int(cy - y0) // 2, 0), seg.residual.shape[0] - 1)
        ix = min(max(int(cx - x0) // 2, 0), seg.residual.shape[1] - 1)
        body = float(seg.residual[iy, ix]) - seg.median
        kind = "disk"
    else:
        ref = _refine(sr.grey, sr.scale, cx - ox, cy - oy, r, seg.sigma, p.appearance)
        if (
            ref is None
            or not p.min_radius_px <= ref[2] <= p.max_radius_px
            or abs(ref[3]) < p.min_snr * seg.contrast_sigma
            or not _inside(ref[0] + ox, ref[1] + oy, ref[2], sr.frame_shape)
        ):
            return None
        cx, cy, r, body, kind = ref[0] + ox, ref[1] + oy, ref[2], ref[3], ref[4]
    quality = fill * min(1.0, abs(body) / (20.0 * seg.sigma))
    return Detection(float(cx), float(cy), float(r), float(quality), float(body), seg.sigma, kind)


def _run(
    frame: NDArray,
    p: DetectorParams,
    prediction: ArrayLike | None,
    roi: tuple[int, int, int, int] | None,
) -> _Outcome:
    # the sub-pixel patch reaches ceil(r + 7) + 2 px beyond a candidate's centre (_refine)
    grey_of = _Grey(frame, margin=int(np.ceil(p.max_radius_px)) + 10)
    pred = None
    if prediction is not None:
        pred = require_point("prediction", prediction, "px (column, row)")
    windows = _windows(frame.shape[:2], p, pred, roi)
    for i, window in enumerate(windows):
        sr = _search(grey_of, window, p, windows[-1])
        cands = sr.cands
        last = i == len(windows) - 1
        if pred is not None:
            cands.sort(key=lambda c: (c.x - pred[0]) ** 2 + (c.y - pred[1]) ** 2)
        else:
            cands.sort(key=_largest_first)
        if not last and (not cands or cands[0].window_edge):
            continue  # nothing there, or cut by the search window: look at the whole region
        # re-acquiring (the prediction's window held nothing, or lies off the frame): nearest
        # first still, but as many as detect_all refines (at least _MAX_TRIES), so that
        # debris nearer the prediction does not hide the particle
        reacquiring = pred is not None and (i > 0 or len(windows) == 1)
        tries = max(p.max_candidates, _MAX_TRIES) if reacquiring else _MAX_TRIES
        for cand in cands[:tries]:
            det = _detection(sr, cand, p)
            if det is not None:
                return _Outcome(det, sr.seg, sr.window, sr.grey8, cand.contour, sr.offset)
        # nothing refined into a particle (debris, a shadow's edge): the next window
    return _Outcome(None, sr.seg, sr.window, sr.grey8, None, sr.offset)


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
        Detector settings (defaults work for both polarities, rims, rings and halos).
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
        ``None`` when no particle-like object is found. Without a prediction, the
        largest round candidate (several particles: see :func:`detect_all`).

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


def detect_all(
    frame: NDArray,
    params: DetectorParams | None = None,
    *,
    prediction: ArrayLike | None = None,
    roi: tuple[int, int, int, int] | None = None,
    polarity: str | None = None,
) -> list[Detection]:
    """Every particle-like object in one frame, best quality first.

    Each candidate blob (round, of an accepted size; those touching the image border
    last) is refined as :func:`detect` refines its choice; candidates whose refined
    radius or contrast is out of range, or whose refined circle is not inside the frame,
    are dropped, and of two detections closer than the larger radius only the better one
    is kept (a rim split from its body).

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W), (H, W, 1) or (H, W, 3)
        Grey or BGR image.
    params : DetectorParams, optional
        Detector settings; at most ``params.max_candidates`` candidates are refined.
    prediction : array_like of shape (2,), optional
        Search only the window of ``params.search_radius_px`` around this
        ``(column, row)``, px (the tracking loop's case; no fall-back to the frame, unless
        that window holds less than 16 × 16 px of it: then the whole frame or ROI).
    roi : tuple of int, optional
        Region of interest ``(x, y, width, height)``, px.
    polarity : {"auto", "dark", "bright"}, optional
        Overrides ``params.polarity``.

    Returns
    -------
    list of Detection
        Sorted by decreasing :attr:`Detection.quality` (empty when nothing is found).

    Raises
    ------
    ValueError
        For a frame of the wrong dtype, shape or size, a bad ROI or prediction.
    """
    p = _params(params, polarity)
    f = validate_frame(frame)
    pred = None
    if prediction is not None:
        pred = require_point("prediction", prediction, "px (column, row)")
    windows = _windows(f.shape[:2], p, pred, roi)
    sr = _search(_Grey(f, margin=int(np.ceil(p.max_radius_px)) + 10), windows[0], p, windows[-1])
    cands = sorted(sr.cands, key=_largest_first)[: p.max_candidates]
    dets = [d for d in (_detection(sr, c, p) for c in cands) if d is not None]
    dets.sort(key=lambda d: -d.quality)
    kept: list[Detection] = []
    for d in dets:
        if all(np.hypot(d.x - k.x, d.y - k.y) >= max(d.radius, k.radius) for k in kept):
            kept.append(d)
    return kept


def detect_stages(
    frame: NDArray,
    params: DetectorParams | None = None,
    *,
    prediction: ArrayLike | None = None,
    roi: tuple[int, int, int, int] | None = None,
    polarity: str | None = None,
) -> tuple[Detection | None, Stages]:
    """Like :func:`detect`, also returning the intermediate images (Fig 11).

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W), (H, W, 1) or (H, W, 3)
        Grey or BGR image.
    params : DetectorParams, optional
        Detector parameters (default ``DetectorParams()``).
    prediction : array_like, shape (2,), optional
        Predicted centre, px; restricts the search to a window around it.
    roi : tuple of 4 int, optional
        Region of interest ``(x, y, width, height)``, px.
    polarity : str, optional
        Overrides ``params.polarity``.

    Returns
    -------
    detection : Detection or None
        As :func:`detect`.
    stages : Stages
        The images of each stage of the chain, cropped to the searched window.
    """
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
    p = params if params is not None else _DEFAULT_PARAMS
    if polarity is not None and polarity != p.polarity:
        p = replace(p, polarity=polarity)
    if p.polarity == "auto" and p.appearance in ("dark", "bright"):
        p = replace(p, polarity=p.appearance)  # an opaque or a bright disk: one polarity
    return p
