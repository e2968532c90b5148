"""Compiled reading of a particle's edge from its radial profile (numba, cached on disk).

:func:`edge_radius` decides the appearance of a candidate (disk, ring, halo or rim) from
its background-subtracted radial profile and measures the radius at the edge that is the
particle's physical edge for that appearance; the rules are documented with
:data:`magcarrier.vision.detect.APPEARANCES` and ``detect._edge_radius``. It works on
about 60 bins, where numpy's per-call overhead was most of a detection's refinement time;
here it is a few µs. The arithmetic is the numpy formulation it replaces, step by step.

Appearance codes (arguments and results): :data:`AUTO`, :data:`DARK`, :data:`BRIGHT`,
:data:`RING`, :data:`HALO`, :data:`RIM`; a measured kind is :data:`DISK`, :data:`RING`,
:data:`HALO` or :data:`RIM`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from magcarrier.vision._fits import fit_rim, quadratic_fit

__all__ = ["AUTO", "BRIGHT", "DARK", "DISK", "HALO", "RIM", "RING", "crossing", "edge_radius"]

AUTO, DARK, BRIGHT, RING, HALO, RIM, DISK = 0, 1, 2, 3, 4, 5, 6

SHARP_PX = 0.6
"""25–75 % width (px) of an unblurred edge sampled at pixel centres."""
HALO_BLUR_PX = 1.1
"""Core-edge blur σ (px) above which a core with a fringe is a defocused bead."""


@numba.njit(cache=True)
def crossing(rr: NDArray[np.float64], prof: NDArray[np.float64], level: float, i0: int) -> float:
    """Radius where ``prof`` first crosses ``level`` going outward from bin ``i0``.

    Parameters
    ----------
    rr : ndarray, shape (K,)
        Bin radii, px, increasing.
    prof : ndarray, shape (K,)
        Profile values.
    level : float
        The level crossed.
    i0 : int
        First bin.

    Returns
    -------
    float
        The crossing (linear interpolation between the two bins), px; NaN if none.
    """
    n = rr.size
    if i0 + 1 >= n:
        return np.nan
    above0 = prof[i0] - level > 0
    for k in range(i0 + 1, n):
        if (prof[k] - level > 0) != above0:
            s0, s1 = prof[k - 1] - level, prof[k] - level
            f = s0 / (s0 - s1) if s0 != s1 else 0.0
            return rr[k - 1] + f * (rr[k] - rr[k - 1])
    return np.nan


@numba.njit(cache=True)
def _integral_edge(rr: NDArray, norm: NDArray, r_a: float, r_b: float) -> float:
    """Edge of a blurred step from ``norm = 1`` to 0: ``r_a + ∫_{r_a}^{r_b} norm dr`` (exact
    for an erf edge); NaN with fewer than 4 bins in ``[r_a, r_b)``."""
    total = 0.0
    first = True
    prev_x = 0.0
    prev_f = 0.0
    count = 0
    for k in range(rr.size):
        if rr[k] >= r_a and rr[k] < r_b:
            if first:
                total = r_a + (rr[k] - r_a) * norm[k]
                first = False
            else:
                total += 0.5 * (norm[k] + prev_f) * (rr[k] - prev_x)
            prev_x, prev_f = rr[k], norm[k]
            count += 1
    return total if count >= 4 else np.nan


@numba.njit(cache=True)
def _argmax_masked(values: NDArray, mask: NDArray) -> tuple[int, float]:
    """First index of the largest ``values`` where ``mask`` (else -inf), and that value."""
    best, at = -np.inf, 0
    for k in range(values.size):
        v = values[k] if mask[k] else -np.inf
        if v > best:
            best, at = v, k
    return at, best


@numba.njit(cache=True)
def edge_radius(
    rr: NDArray[np.float64],
    prof: NDArray[np.float64],
    wt: NDArray[np.float64],
    n: NDArray[np.float64],
    r0: float,
    appearance: int,
) -> tuple[bool, float, float, int, float, float, float]:
    """Radius, contrast and appearance of a candidate from its radial profile.

    Parameters
    ----------
    rr, prof, wt, n : ndarray, shape (K,)
        Bin radii (px), mean residuals (grey levels), weights (1 / noise of each mean)
        and pixel counts of the radial profile.
    r0 : float
        The candidate's segmented radius, px.
    appearance : int
        Requested appearance code (:data:`AUTO` decides from the profile).

    Returns
    -------
    ok : bool
        ``False`` when no edge is found.
    radius : float
        Edge radius, px.
    contrast : float
        Body level (a rim's level for a rim), grey levels.
    kind : int
        :data:`DISK`, :data:`RING`, :data:`HALO` or :data:`RIM`.
    band_sign : float
        Sign of the edge band (0 when there is none).
    band_lo, band_hi : float
        Radial span of the band, px.
    """
    fail = (False, 0.0, 0.0, DISK, 0.0, 0.0, 0.0)
    k_n = rr.size
    # the body level: the mean of the pixels of the inner 30 % (bins weighted by their pixel
    # counts), well inside any edge band or blur
    lim_in = max(0.3 * r0, 1.0)
    s_n, s_pn = 0.0, 0.0
    for k in range(k_n):
        if rr[k] < lim_in:
            s_n += n[k]
            s_pn += prof[k] * n[k]
    body = s_pn / s_n if s_n > 0 else prof[0]
    within = rr < r0 + 3.0  # the candidate's own profile; farther out: neighbours, debris
    big = 0
    best = -1.0
    for k in range(k_n):  # argmax of |prof|·within (zeros outside count as candidates)
        v = abs(prof[k]) if within[k] else 0.0
        if v > best:
            best, big = v, k
    peak = prof[big]
    sb = 1.0 if body >= 0 else -1.0
    # the strongest excursion of the other polarity, and of the body's own beyond the core
    i_opp, opp = _argmax_masked(-sb * prof, within)
    i_same, same = _argmax_masked(sb * prof, within & (rr > 0.3 * r0))
    lobe_sign = -sb
    # Classify the appearance. Each test weighs a level against 4 noise σ of its bin (wt is
    # 1 / the noise of a bin's mean): a body within 4σ of zero counts as absent, a band must
    # exceed 4σ. A body weaker than 30 % of the peak is at the background level: a rim.
    if abs(body) < max(0.3 * abs(peak), 4.0 / wt[0]) or appearance == RIM:
        kind = RIM
        lobe_sign = 1.0 if peak >= 0 else -1.0
    elif opp > max(0.15 * abs(body), 4.0 / wt[i_opp]):
        kind = RING  # a band of the other polarity around the core
    elif same > 1.25 * abs(body) + 4.0 / wt[i_same]:
        kind = RING  # a rim of the body's polarity, stronger than the body
        lobe_sign = sb
    else:
        kind = DISK
    # a requested appearance overrides the classification (a ring or halo is measured on its
    # band even where the band is too weak to pass the tests above)
    if appearance == DARK or appearance == BRIGHT:
        kind = DISK
    elif (appearance == RING or appearance == HALO) and kind == DISK:
        kind = RING
    if kind == DISK:
        norm = prof / body
        r_half = crossing(rr, norm, 0.5, 0)
        if math.isnan(r_half):
            return fail
        r_a = max(0.3 * r_half, r_half - 2.5)  # on the plateau, > 3 blur σ inside
        radius = _integral_edge(rr, norm, r_a, r_half + 3.0)
        if math.isnan(radius):
            return fail
        return True, radius, body, DISK, 0.0, 0.0, 0.0
    # the outermost lobe: the extreme beyond the core (or the rim itself); a band of the
    # other polarity lies beyond the profile's zero crossing, and is sought from there
    z = np.nan
    if kind == RING and lobe_sign != sb:
        z = crossing(rr, prof, 0.0, 0)  # core → band
    start = 0 if math.isnan(z) else int(np.searchsorted(rr, z))
    if start >= k_n:
        return fail
    im, _ = _argmax_masked(lobe_sign * prof[start:], rr[start:] < r0 + 3.0)
    im += start
    lobe = prof[im]
    if lobe_sign * lobe <= 0:
        return fail
    # parabolic vertex of the lobe over ±1.5 px: the fringe's minimum without bin noise
    near = np.abs(rr - rr[im]) <= 1.5
    r_m = rr[im]
    if np.count_nonzero(near) >= 5:
        _, c2, c1, _ = quadratic_fit(rr[near] - rr[im], prof[near], wt[near])
        if c2 * lobe_sign < 0:
            r_m = min(max(rr[im] - c1 / (2 * c2), rr[im] - 1.5), rr[im] + 1.5)
    r_out = crossing(rr, prof, 0.5 * lobe, im)  # the band's outer half-level crossing
    if math.isnan(r_out):
        return fail
    if not math.isnan(z) and appearance != RING:
        # blur of the core → band edge: its slope at the zero crossing
        sl = np.abs(rr - z) <= 0.75
        slope = 0.0
        if np.count_nonzero(sl) >= 3:
            x, y = rr[sl], prof[sl]
            dx = x - x.mean()
            den = dx @ dx
            slope = (dx @ (y - y.mean())) / den if den > 0 else 0.0
        # a step of height h blurred by a Gaussian of σ has the largest slope h / (√(2π) σ),
        # at its middle: σ from the step body → lobe and the slope at the zero crossing
        # (near that middle)
        blur = (
            (abs(body) + abs(lobe)) / (math.sqrt(2 * math.pi) * abs(slope))
            if slope != 0
            else np.inf
        )
        if appearance == HALO or blur > HALO_BLUR_PX:
            # defocused: the zero crossing lies inside the physical edge and the fringe's
            # extreme outside it; the radius is midway
            return True, 0.5 * (z + r_m), body, HALO, lobe_sign, z, r_out + 1.0
    # the band is the particle's edge zone: its outer edge. A sharp flank (25–75 % in less
    # than SHARP_PX) is the edge itself; a blurred one is fitted with a blurred
    # disk-with-rim, whose edge the half crossing of a narrow band overestimates.
    q1 = crossing(rr, prof, 0.75 * lobe, im)
    q3 = crossing(rr, prof, 0.25 * lobe, im)
    # the band's inner edge: the zero crossing, else the outer flank mirrored about the lobe
    r_in = z if not math.isnan(z) else max(r_m - (r_out - r_m), 0.3 * r_out)
    contrast = lobe if kind == RIM else body
    has_band = lobe_sign != sb or kind == RIM
    band_lo, band_hi = (r_in, r_out + 1.0) if has_band else (0.0, 0.0)
    b_sign = lobe_sign if band_hi > 0 else 0.0
    if not math.isnan(q1) and not math.isnan(q3) and q3 - q1 < SHARP_PX:
        return True, r_out, contrast, kind, b_sign, band_lo, band_hi
    # the fit starts at the crossings (rim and inner contrasts, outer radius, band width,
    # blur σ) and only removes the blur's bias: a radius it moved by 25 % or more is not
    # trusted, and the crossing is kept
    dom = rr < r_out + 3.5
    q0 = np.array([lobe, body - lobe, r_out, max(r_out - r_in, 0.5), 0.7])
    ok, q5 = fit_rim(rr[dom], prof[dom], wt[dom], q0, 6)
    radius = r_out
    if ok and abs(q5[2] - r_out) < 0.25 * r_out:
        radius = q5[2]
    return True, radius, contrast, kind, b_sign, band_lo, band_hi
