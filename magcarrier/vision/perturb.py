"""Known changes to a frame, to test a detector on frames without a ground truth.

A real frame has no true centre, but its changes do: shifted by a known sub-pixel amount
(:func:`shifted`), a particle's centre must move by that amount; with white noise
(:func:`with_white_noise`) or impulses (:func:`with_impulses`) added, or cut so that a
particle lies near the border (:func:`cut_near`), it must stay where the unchanged frame
has it. The benchmark (``tests/bench/bench_vision.py``) and the detector's tests run our
detector and trackpy's on the same changed frames.

Frames are uint8 or uint16 arrays of shape (H, W); the changed frame has the same dtype,
values rounded and clipped to its range.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import ParameterError, require, require_in_range

__all__ = ["cut_near", "shifted", "with_impulses", "with_white_noise"]


def _grey(frame: object) -> NDArray:
    f = np.asarray(frame)
    require(f.dtype in (np.uint8, np.uint16) and f.ndim == 2, "frame", f"{f.dtype} {f.shape}",
            "a uint8 or uint16 array of shape (H, W)")  # fmt: skip
    return f


def _as(frame: NDArray, values: NDArray) -> NDArray:
    top = np.iinfo(frame.dtype).max
    return np.clip(np.rint(values), 0, top).astype(frame.dtype)


def shifted(frame: ArrayLike, shift: ArrayLike) -> NDArray:
    """The frame moved by ``shift = (dx, dy)`` px (columns, rows), by cubic-spline
    interpolation (:func:`scipy.ndimage.shift`, order 3; edges extended by their nearest
    pixel).

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W)
    shift : array_like of 2 floats
        px, each within ±``min(H, W) / 4``.

    Returns
    -------
    ndarray, shape (H, W), the frame's dtype
    """
    from scipy import ndimage

    f = _grey(frame)
    s = np.asarray(shift, dtype=float)
    bound = min(f.shape) / 4.0
    require(s.shape == (2,) and bool(np.all(np.isfinite(s))), "shift", shift, "(dx, dy), finite")
    for name, v in zip(("shift dx", "shift dy"), s, strict=True):
        require_in_range(name, float(v), -bound, bound)
    return _as(f, ndimage.shift(f.astype(float), s[::-1], order=3, mode="nearest"))


def with_white_noise(frame: ArrayLike, sigma: float, rng: np.random.Generator) -> NDArray:
    """The frame plus Gaussian white noise of ``sigma`` grey levels per pixel.

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W)
    sigma : float
        Grey levels of the frame's dtype, in [0, 1e4].
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (H, W), the frame's dtype
    """
    f = _grey(frame)
    require_in_range("sigma", sigma, 0.0, 1e4)
    return _as(f, f + rng.normal(0.0, sigma, f.shape))


def with_impulses(frame: ArrayLike, share: float, rng: np.random.Generator) -> NDArray:
    """The frame with a ``share`` of its pixels, chosen at random, set to 0 or to the
    dtype's largest value (salt-and-pepper noise, half each).

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W)
    share : float
        In [0, 1].
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (H, W), the frame's dtype
    """
    f = _grey(frame)
    require_in_range("share", share, 0.0, 1.0)
    out = f.copy()
    u = rng.random(f.shape)
    out[u < share / 2] = 0
    out[u > 1 - share / 2] = np.iinfo(f.dtype).max
    return out


def cut_near(
    frame: ArrayLike, point: ArrayLike, side: str, gap: float
) -> tuple[NDArray, tuple[int, int]] | None:
    """The frame cut on one ``side`` so that ``point`` is ``gap`` px from that edge.

    The image spans −0.5 … W − 0.5 (pixel centres at 0 … W − 1): the cut falls at the
    pixel boundary nearest ``point ∓ gap``.

    Parameters
    ----------
    frame : ndarray of uint8 or uint16, shape (H, W)
    point : array_like of 2 floats
        ``(column, row)``, px.
    side : {"left", "top", "right", "bottom"}
    gap : float
        px, > 0.

    Returns
    -------
    (crop, offset) or None
        The contiguous crop and its first pixel ``(column, row)`` in the frame; None when
        the frame does not reach that far.

    Raises
    ------
    ParameterError
        For a bad frame, point, side or gap.
    """
    f = _grey(frame)
    p = np.asarray(point, dtype=float)
    require(
        p.shape == (2,) and bool(np.all(np.isfinite(p))), "point", point, "(column, row), finite"
    )
    sides = ("left", "top", "right", "bottom")
    if side not in sides:
        raise ParameterError("side", side, "one of " + ", ".join(sides))
    require_in_range("gap", gap, 0.0, None, lo_open=True)
    k = sides.index(side)
    centre, size = p[k % 2], f.shape[1 - k % 2]
    a = round(centre - gap + 0.5) if k < 2 else round(centre + gap + 0.5)
    if not (0 <= a < size if k < 2 else 0 < a <= size):  # the crop holds a pixel at least
        return None
    cut = [np.s_[:, a:], np.s_[a:], np.s_[:, :a], np.s_[:a]][k]
    offset = [(a, 0), (0, a), (0, 0), (0, 0)][k]
    return np.ascontiguousarray(f[cut]), offset
