"""Compiled inner loops of the detector's sub-pixel stage (numba, cached on disk).

The sub-pixel stage works on a patch of about 30×30 pixels around one candidate: a plane
fitted to an annulus, an iterated weighted centroid, a radial profile in 0.25 px bins and,
for a defocused bead, a fringe's extreme along each of many rays. In numpy each step is a
dozen calls on a thousand pixels, so the cost is the calls' overhead (≈ 1 ms per
candidate); here each is one pass over the patch's pixels (tens of µs). The arithmetic is
that of the numpy formulation it replaces (same selections, same normal equations); only
the order of summation differs (round-off). The normal equations are solved by
:func:`magcarrier.vision._fits.solve3`.

Compiled on first use (a few seconds once per machine: ``cache=True`` keeps the machine
code in ``__pycache__``; later processes load it in milliseconds).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from magcarrier.vision._fits import solve3

__all__ = [
    "annulus_plane",
    "bicubic",
    "centroid",
    "kasa_circle",
    "profile_core",
    "radial_bins",
    "ray_extremes",
    "robust_stats",
    "warm_up",
]


@numba.njit(cache=True)
def annulus_plane(
    patch: NDArray[np.float64],
    u0: int,
    v0: int,
    x: float,
    y: float,
    r_in: float,
    r_out: float,
    clip: float,
) -> tuple[int, NDArray[np.float64]]:
    """Plane ``c0 + c1·(u - x) + c2·(v - y)`` fitted to the patch's annulus, outliers dropped.

    Parameters
    ----------
    patch : ndarray, shape (H, W)
        Grey values (8-bit scale), float64; pixel ``[i, j]`` is at column ``u0 + j``,
        row ``v0 + i``.
    u0, v0 : int
        Column and row of the patch's first pixel, px.
    x, y : float
        Centre of the annulus, px.
    r_in, r_out : float
        Annulus ``r_in <= d < r_out``, px.
    clip : float
        Residual beyond which an annulus pixel is an outlier (a neighbour or debris) and
        the plane is refitted without it, when >= 12 pixels remain, grey levels.

    Returns
    -------
    n : int
        Pixels in the annulus (the caller needs >= 12).
    coef : ndarray, shape (3,)
        ``c0`` (grey levels), ``c1``, ``c2`` (grey levels / px).
    """
    h, w = patch.shape
    ri2, ro2 = r_in * r_in, r_out * r_out
    coef = np.zeros(3)
    n0 = 0
    for rnd in range(2):
        a = np.zeros((3, 3))
        b = np.zeros(3)
        n = 0
        n_out = 0
        for i in range(h):
            dv = v0 + i - y
            for j in range(w):
                du = u0 + j - x
                d2 = du * du + dv * dv
                if d2 < ri2 or d2 >= ro2:
                    continue
                val = patch[i, j]
                if rnd == 1 and abs(val - coef[0] - coef[1] * du - coef[2] * dv) > clip:
                    n_out += 1
                    continue
                n += 1
                a[0, 0] += 1.0
                a[0, 1] += du
                a[0, 2] += dv
                a[1, 1] += du * du
                a[1, 2] += du * dv
                a[2, 2] += dv * dv
                b[0] += val
                b[1] += du * val
                b[2] += dv * val
        if rnd == 0:
            n0 = n
            if n < 12:
                return n, coef
        elif n_out == 0 or n < 12:
            break  # nothing to drop, or too little left: keep the first fit
        a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
        ok, sol = solve3(a, b)
        if not ok:
            return 0, coef
        coef = sol
    return n0, coef


@numba.njit(cache=True)
def centroid(
    mag: NDArray[np.float64], u0: int, v0: int, x: float, y: float, r_c: float, iterations: int
) -> tuple[bool, float, float]:
    """Iterated ``mag``-weighted centroid of the pixels within ``r_c`` of the current centre.

    Parameters
    ----------
    mag : ndarray, shape (H, W)
        Non-negative weights (|residual| above the noise), float64.
    u0, v0 : int
        Column and row of the first pixel, px.
    x, y : float
        Starting centre, px.
    r_c : float
        Radius of the disk averaged, px.
    iterations : int
        Number of iterations.

    Returns
    -------
    ok : bool
        ``False`` when a disk holds no weight.
    cx, cy : float
        Centre, px.
    """
    h, w = mag.shape
    rc2 = r_c * r_c
    cx, cy = x, y
    for _ in range(iterations):
        tot = 0.0
        su = 0.0
        sv = 0.0
        for i in range(h):
            ey = v0 + i - cy
            for j in range(w):
                ex = u0 + j - cx
                if ex * ex + ey * ey < rc2:
                    m = mag[i, j]
                    tot += m
                    su += m * (u0 + j)
                    sv += m * (v0 + i)
        if not tot > 0:
            return False, cx, cy
        cx, cy = su / tot, sv / tot
    return True, cx, cy


@numba.njit(cache=True)
def radial_bins(
    res: NDArray[np.float64], u0: int, v0: int, cx: float, cy: float, r_max: float, width: float
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Radial profile sums about ``(cx, cy)``: bins of ``width`` px out to ``r_max``.

    Parameters
    ----------
    res : ndarray, shape (H, W)
        Values (background-subtracted residual), float64.
    u0, v0 : int
        Column and row of the first pixel, px.
    cx, cy : float
        Centre, px.
    r_max : float
        Pixels with distance ``< r_max`` are binned, px.
    width : float
        Bin width, px.

    Returns
    -------
    count : ndarray of int64, shape (K,)
        Pixels per bin, ``K = floor(r_max / width) + 1``.
    sum_r : ndarray, shape (K,)
        Sum of the pixels' distances, px.
    sum_v : ndarray, shape (K,)
        Sum of their values.
    """
    h, w = res.shape
    k = int(r_max / width) + 1
    cnt = np.zeros(k, np.int64)
    sr = np.zeros(k)
    sv = np.zeros(k)
    r2 = r_max * r_max
    inv = 1.0 / width
    for i in range(h):
        ey = v0 + i - cy
        for j in range(w):
            ex = u0 + j - cx
            d2 = ex * ex + ey * ey
            if d2 < r2:
                d = math.sqrt(d2)
                b = min(int(d * inv), k - 1)
                cnt[b] += 1
                sr[b] += d
                sv[b] += res[i, j]
    return cnt, sr, sv


@numba.njit(cache=True, inline="always")
def _cubic(t: float) -> tuple[float, float, float, float]:
    """Keys' cubic convolution weights (a = −0.75, OpenCV's ``INTER_CUBIC``) of the four
    samples at offsets −1, 0, 1, 2 for a point ``t`` in [0, 1) past the second."""
    a = -0.75
    t1, t2 = 1.0 + t, 1.0 - t
    w0 = ((a * t1 - 5.0 * a) * t1 + 8.0 * a) * t1 - 4.0 * a
    w1 = ((a + 2.0) * t - (a + 3.0)) * t * t + 1.0
    w2 = ((a + 2.0) * t2 - (a + 3.0)) * t2 * t2 + 1.0
    return w0, w1, w2, 1.0 - w0 - w1 - w2


@numba.njit(cache=True)
def bicubic(img: NDArray[np.float64], x: float, y: float) -> float:
    """``img`` interpolated at column ``x``, row ``y`` (px from its first pixel; at least
    1 px inside its edge on every side, 2 px on the far sides), by cubic convolution.

    OpenCV's ``cv2.remap`` (``INTER_CUBIC``, the same kernel; the reference in the tests)
    cannot be called from inside this module's compiled loops, and calling it per ray
    pass from Python made a halo's refinement 2.4× slower.
    """
    ix, iy = math.floor(x), math.floor(y)
    ax0, ax1, ax2, ax3 = _cubic(x - ix)
    ay0, ay1, ay2, ay3 = _cubic(y - iy)
    out = 0.0
    for r, a in ((iy - 1, ay0), (iy, ay1), (iy + 1, ay2), (iy + 2, ay3)):
        out += a * (ax0 * img[r, ix - 1] + ax1 * img[r, ix] + ax2 * img[r, ix + 1]
                    + ax3 * img[r, ix + 2])  # fmt: skip
    return out


@numba.njit(cache=True)
def ray_extremes(
    res: NDArray[np.float64],
    u0: int,
    v0: int,
    cx: float,
    cy: float,
    sign: float,
    lo: float,
    hi: float,
    rays: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Where a fringe peaks along each of ``rays`` rays from ``(cx, cy)``: points and which
    are valid.

    Each ray (angles ``2πk / rays``) is sampled every 0.25 px from ``lo`` to ``hi`` by
    cubic convolution (:func:`bicubic`); its largest ``sign·res`` sample (not the first or
    last) and the two beside it give a parabolic vertex. Sampling the image along rays,
    where binning pixels by sector gave bins of one or two pixels, makes the points
    follow a sub-pixel shift of the image smoothly (trackpy's ``locate_brightfield_ring``
    samples rays too).

    Parameters
    ----------
    res : ndarray, shape (H, W)
        Residual, float64.
    u0, v0 : int
        Column and row of the first pixel, px.
    cx, cy : float
        Centre, px.
    sign : float
        +1 for a bright fringe, -1 for a dark one.
    lo, hi : float
        Radial span of the band, px (``hi - lo >= 0.75``).
    rays : int
        Number of rays.

    Returns
    -------
    px, py : ndarray, shape (rays,)
        The fringe's point on each ray, px.
    ok : ndarray of bool, shape (rays,)
        Rays whose samples all lie at least 1 px inside the patch (2 px on its far sides,
        which the cubic kernel's reach needs; a patch is cut only by the image border)
        with a strict maximum inside the band.
    """
    h, w = res.shape
    m = int((hi - lo) / 0.25) + 1
    px = np.zeros(rays)
    py = np.zeros(rays)
    ok = np.zeros(rays, np.bool_)
    prof = np.empty(m)
    for k in range(rays):
        th = 2.0 * math.pi * k / rays
        c, s = math.cos(th), math.sin(th)
        xa, ya = cx - u0 + lo * c, cy - v0 + lo * s
        xb, yb = cx - u0 + (lo + 0.25 * (m - 1)) * c, cy - v0 + (lo + 0.25 * (m - 1)) * s
        if min(xa, xb) < 1.0 or max(xa, xb) > w - 3.0 or min(ya, yb) < 1.0 or max(ya, yb) > h - 3.0:
            continue
        for j in range(m):
            r = lo + 0.25 * j
            prof[j] = sign * bicubic(res, cx - u0 + r * c, cy - v0 + r * s)
        best, b = -np.inf, 1
        for j in range(1, m - 1):
            if prof[j] > best:
                best, b = prof[j], j
        den = prof[b - 1] - 2.0 * prof[b] + prof[b + 1]
        if not den < 0:
            continue
        off = min(max(0.5 * (prof[b - 1] - prof[b + 1]) / den, -1.0), 1.0)
        r = lo + 0.25 * (b + off)
        px[k] = cx + r * c
        py[k] = cy + r * s
        ok[k] = True
    return px, py, ok


@numba.njit(cache=True)
def kasa_circle(
    px: NDArray[np.float64], py: NDArray[np.float64], ok: NDArray[np.bool_], x0: float, y0: float
) -> tuple[bool, float, float]:
    """Centre of the algebraic (Kåsa) least-squares circle through the valid points.

    Minimises ``Σ (x² + y² + D x + E y + F)²`` over ``D, E, F`` (normal equations); the
    centre is ``(-D/2, -E/2)``.

    Parameters
    ----------
    px, py : ndarray, shape (N,)
        Points, px.
    ok : ndarray of bool, shape (N,)
        Which points to use.
    x0, y0 : float
        A point near the centre, px: the sums are taken about it (conditioning).

    Returns
    -------
    ok : bool
        ``False`` when the points do not determine a circle.
    x, y : float
        Centre, px.
    """
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for k in range(px.size):
        if not ok[k]:
            continue
        x, y = px[k] - x0, py[k] - y0
        z = -(x * x + y * y)
        a[0, 0] += x * x
        a[0, 1] += x * y
        a[0, 2] += x
        a[1, 1] += y * y
        a[1, 2] += y
        a[2, 2] += 1.0
        b[0] += x * z
        b[1] += y * z
        b[2] += z
    a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
    good, sol = solve3(a, b)
    return good, x0 - 0.5 * sol[0], y0 - 0.5 * sol[1]


@numba.njit(cache=True)
def profile_core(
    grey: NDArray,
    scale: float,
    u0: int,
    v0: int,
    x: float,
    y: float,
    r0: float,
    sigma: float,
    width: float,
) -> tuple[
    bool,
    float,
    float,
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """The sub-pixel stage on one patch: background plane, centre, radial profile.

    The plane fitted to the annulus ``r0 + 2.5 <= d < r0 + 6.5`` about ``(x, y)``
    (:func:`annulus_plane`, outliers beyond 3σ dropped) is subtracted; the centre is the
    centroid (:func:`centroid`, three iterations within ``r0 + 1.5``) of ``|res| - 2σ``
    clipped at 0; the profile is binned about it out to ``r0 + 4.5`` (:func:`radial_bins`)
    and its empty bins dropped.

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        The patch's grey values (any numeric dtype; a view is fine).
    scale : float
        Factor to the 8-bit scale.
    u0, v0 : int
        Column and row of the patch's first pixel, px.
    x, y : float
        The candidate's centre, px.
    r0 : float
        The candidate's segmented radius, px.
    sigma : float
        Residual noise σ, grey levels.
    width : float
        Profile bin width, px.

    Returns
    -------
    ok : bool
        ``False`` when the annulus has < 12 pixels or a centroid has no weight.
    cx, cy : float
        Centre, px.
    res : ndarray, shape (H, W)
        Background-subtracted patch.
    rr, prof, wt, n : ndarray, shape (K,)
        The non-empty bins' mean radius (px), mean residual, weight ``√n / σ`` (1 / the
        noise of the mean) and pixel count.
    """
    h, w = grey.shape
    patch = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            patch[i, j] = grey[i, j] * scale
    res = np.empty((h, w))
    n_ring, coef = annulus_plane(patch, u0, v0, x, y, r0 + 2.5, r0 + 6.5, 3.0 * sigma)
    empty = np.zeros(0)
    if n_ring < 12:
        return False, x, y, res, empty, empty, empty, empty
    mag = np.empty((h, w))
    for i in range(h):
        dv = v0 + i - y
        for j in range(w):
            r = patch[i, j] - coef[0] - coef[1] * (u0 + j - x) - coef[2] * dv
            res[i, j] = r
            m = abs(r) - 2.0 * sigma
            mag[i, j] = m if m > 0.0 else 0.0
    ok, cx, cy = centroid(mag, u0, v0, x, y, r0 + 1.5, 3)
    if not ok:
        return False, cx, cy, res, empty, empty, empty, empty
    cnt, sr, sv = radial_bins(res, u0, v0, cx, cy, r0 + 4.5, width)
    k = 0
    for b in range(cnt.size):
        k += cnt[b] > 0
    rr, prof, wt, n = np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    k = 0
    for b in range(cnt.size):
        if cnt[b] > 0:
            c = float(cnt[b])
            rr[k], prof[k], wt[k], n[k] = sr[b] / c, sv[b] / c, math.sqrt(c) / sigma, c
            k += 1
    return True, cx, cy, res, rr, prof, wt, n


@numba.njit(cache=True)
def robust_stats(img: NDArray[np.uint8], row_step: int) -> tuple[float, float]:
    """Median and robust σ (``1.4826·MAD``, at least 1) of an 8-bit image's every
    ``row_step``-th row, from its histogram (integer grey levels, as ``cv2.calcHist``).

    Parameters
    ----------
    img : ndarray of uint8, shape (H, W)
        Image.
    row_step : int
        Row subsampling (>= 1).

    Returns
    -------
    median : float
        The lower median grey level.
    sigma : float
        ``max(1.4826·MAD, 1)``, grey levels, the MAD being the smallest ``d`` with at
        least half the pixels within ``median ± d``.
    """
    hist = np.zeros(256, np.int64)
    h, w = img.shape
    for i in range(0, h, row_step):
        for j in range(w):
            hist[img[i, j]] += 1
    total = 0
    for v in range(256):
        total += hist[v]
    half = total / 2.0
    cum = 0
    med = 255
    for v in range(256):
        cum += hist[v]
        if cum >= half:
            med = v
            break
    inside = hist[med]
    d = 0
    while inside < half and d < 256:
        d += 1
        if med + d <= 255:
            inside += hist[med + d]
        if med - d >= 0:
            inside += hist[med - d]
    return float(med), max(1.4826 * d, 1.0)


def warm_up() -> None:
    """Load (or, on a cold cache, compile) every loop of this module, of
    :mod:`magcarrier.vision._edges` and of the fits they call
    (:mod:`magcarrier.vision._fits`) now, on tiny inputs.

    numba compiles a function at its first call: a loop that meets its first halo (say)
    mid-run would pay the load there. Callers with a deadline (the rig loop, through
    :meth:`magcarrier.vision.tracker.ParticleFollower.warm_up`) call this first.
    """
    from magcarrier.vision import _edges

    yy, xx = np.mgrid[0:24, 0:24].astype(np.float64)
    patch = (100.0 - 40.0 * (np.hypot(xx - 11.5, yy - 11.5) < 5.0)).astype(np.uint8)
    _, cx, cy, res, rr, prof, wt, n = profile_core(patch, 1.0, 0, 0, 11.5, 11.5, 5.0, 2.0, 0.25)
    # the detector passes views (slices) of uint8 and uint16 frames: their own signatures
    profile_core(patch[1:, 1:], 1.0, 1, 1, 11.5, 11.5, 5.0, 2.0, 0.25)
    profile_core(patch.astype(np.uint16)[1:, 1:], 0.5, 1, 1, 11.5, 11.5, 5.0, 2.0, 0.25)
    px, py, good = ray_extremes(res, 0, 0, cx, cy, -1.0, 3.0, 6.0, 64)
    kasa_circle(px, py, good, cx, cy)
    robust_stats(np.zeros((8, 8), np.uint8), 1)
    for code in (_edges.AUTO, _edges.RING, _edges.HALO, _edges.RIM):
        _edges.edge_radius(rr, prof, wt, n, 5.0, code)
