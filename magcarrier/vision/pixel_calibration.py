"""Camera calibration: image pixels ↔ metres in the reservoir frame.

Image axes: column ``u`` grows to the right, row ``v`` grows downwards, pixel
``(u, v)`` is the centre of the pixel in column ``u`` and row ``v``. The camera
looks down (−z) on the water plane, so with no rotation the column axis is the
reservoir's +x and the row axis is its −y (a reflection, since the image is
left-handed when seen from above).

Default choice (documented for the rig): **7.0 µm per pixel** on a 640×480
sensor, i.e. a 4.48 mm × 3.36 mm field of view centred on the reservoir centre.
The whole 3 mm × 3 mm region of interest of the paper is in view, with 0.74 mm
of margin left and right and 0.18 mm top and bottom (a particle centred on the
ROI boundary is 18 px clear of the image border), and the 100 µm particle spans
14.3 px. A real 1,000× USB microscope at full zoom gives a smaller field (and a
larger particle image); we keep the whole ROI in view so the simulated rig never
loses the particle at the ROI edge, at the price of a particle slightly smaller
than the 17–33 px of a higher zoom. Sub-pixel accuracy does not suffer (≈ 0.03–0.06
px RMS on the rendered frames, see the vision notebook).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    require,
    require_finite,
    require_int,
    require_points,
    require_positive,
)

__all__ = ["DEFAULT_PIXEL_SIZE", "PARTICLE_DIAMETER", "Calibration", "require_point"]

DEFAULT_PIXEL_SIZE = 7.0e-6
"""Default pixel size on the water plane, m/px."""


def require_point(name: str, value: ArrayLike, unit: str) -> NDArray[np.float64]:
    """Return one planar point (or vector) as a float64 array of shape (2,).

    Parameters
    ----------
    name : str
        Parameter name for the error message.
    value : array_like of shape (2,)
        The point, in ``unit``.
    unit : str
        Unit named in the error message (``"px (column, row)"``, ``"metres"`` ...).

    Raises
    ------
    ParameterError
        (a ``ValueError``) unless ``value`` is two finite numbers.
    """
    p = np.asarray(value, dtype=float)
    require(p.shape == (2,) and bool(np.all(np.isfinite(p))), name, p, f"2 finite {unit}")
    return p


PARTICLE_DIAMETER = 100e-6
"""Nominal particle diameter (Micromod PLA-M, 100 µm), m."""


@dataclass(frozen=True)
class Calibration:
    """Similarity transform between image pixels and the reservoir frame.

    ``world = origin + pixel_size · R(rotation) · diag(1, -1) · (px - center_px)``.

    Parameters
    ----------
    pixel_size : float
        Size of one pixel on the water plane, m/px (> 0).
    width, height : int
        Image size, px.
    center_px : tuple of float, optional
        Pixel ``(u, v)`` that images ``origin``; default the image centre
        ``((width - 1) / 2, (height - 1) / 2)``.
    origin : tuple of float
        Reservoir-frame point ``(x, y)`` at ``center_px``, m.
    rotation : float
        Angle from the reservoir +x axis to the image column axis, rad
        (counter-clockwise seen from above), in [-π, π].
    """

    pixel_size: float = DEFAULT_PIXEL_SIZE
    width: int = 640
    height: int = 480
    center_px: tuple[float, float] | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    rotation: float = 0.0

    def __post_init__(self) -> None:
        require_positive("pixel_size", self.pixel_size)
        require_int("width", self.width, minimum=8)
        require_int("height", self.height, minimum=8)
        if self.center_px is None:
            object.__setattr__(self, "center_px", ((self.width - 1) / 2.0, (self.height - 1) / 2.0))
        c = require_point("center_px", self.center_px, "px")
        o = require_point("origin", self.origin, "metres")
        rot = require_finite("rotation", self.rotation)
        require(-math.pi <= rot <= math.pi, "rotation", rot, "in [-pi, pi]")
        object.__setattr__(self, "center_px", (float(c[0]), float(c[1])))
        object.__setattr__(self, "origin", (float(o[0]), float(o[1])))

    # -- the linear part -------------------------------------------------------------
    @property
    def matrix(self) -> NDArray[np.float64]:
        """(2, 2) matrix mapping pixel offsets to metres, m/px."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return self.pixel_size * np.array([[c, s], [s, -c]])

    @property
    def field_of_view(self) -> tuple[float, float]:
        """Width and height of the imaged area on the water plane, m."""
        return self.width * self.pixel_size, self.height * self.pixel_size

    def to_world(self, px: ArrayLike) -> NDArray[np.float64]:
        """Map pixel coordinates to the reservoir frame.

        Parameters
        ----------
        px : array_like, shape (..., 2)
            ``(column, row)`` pixel coordinates (sub-pixel allowed).

        Returns
        -------
        ndarray, shape (..., 2)
            ``(x, y)`` in m.
        """
        p = require_points("px", px, dim=2)
        m_t, _, center, origin = self._maps
        return (p - center) @ m_t + origin

    def to_pixels(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Map reservoir-frame points (m, shape (..., 2)) to ``(column, row)`` px."""
        w = require_points("xy", xy, dim=2)
        _, inv_t, center, origin = self._maps
        return (w - origin) @ inv_t + center

    @cached_property
    def _maps(self) -> tuple[NDArray[np.float64], ...]:
        """``(matrix.T, inv(matrix).T, center_px, origin)`` as arrays, built once (per-frame
        callers: the rig loop, the renderer)."""
        m = self.matrix
        return m.T, np.linalg.inv(m).T, np.asarray(self.center_px), np.asarray(self.origin)

    def length_to_pixels(self, length: float) -> float:
        """Convert a length on the water plane (m) to pixels."""
        return require_positive("length", length, allow_zero=True) / self.pixel_size

    def contains(self, xy: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether points (m, (..., 2)) image at least ``margin`` m inside the frame."""
        p = self.to_pixels(xy)
        m = require_positive("margin", margin, allow_zero=True) / self.pixel_size
        u, v = p[..., 0], p[..., 1]
        return (
            (u >= -0.5 + m)
            & (u <= self.width - 0.5 - m)
            & (v >= -0.5 + m)
            & (v <= self.height - 0.5 - m)
        )

    # -- constructors ----------------------------------------------------------------
    @classmethod
    def from_particle(
        cls,
        radius_px: float,
        diameter: float = PARTICLE_DIAMETER,
        **kwargs: object,
    ) -> Calibration:
        """Calibrate from a detected particle of known size (the paper's way).

        Parameters
        ----------
        radius_px : float
            Detected particle radius, px.
        diameter : float
            True particle diameter, m (100 µm by default).
        **kwargs
            Other :class:`Calibration` fields (``width``, ``height``, ``center_px``,
            ``origin``, ``rotation``).
        """
        r = require_positive("radius_px", radius_px)
        d = require_positive("diameter", diameter)
        return cls(pixel_size=d / (2.0 * r), **kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_length(
        cls,
        p0: ArrayLike,
        p1: ArrayLike,
        length: float,
        **kwargs: object,
    ) -> Calibration:
        """Calibrate the pixel size from two image points a known distance apart.

        For a length seen in the frame (the reservoir's 10 mm width, a stage
        micrometer's divisions), independent of how large the optics make a
        particle look.

        Parameters
        ----------
        p0, p1 : array_like of shape (2,)
            The two points ``(column, row)``, px (sub-pixel allowed), distinct.
        length : float
            Their distance on the water plane, m (> 0).
        **kwargs
            Other :class:`Calibration` fields (``width``, ``height``, ``center_px``,
            ``origin``, ``rotation``).

        Returns
        -------
        Calibration
            ``pixel_size = length / |p1 - p0|``.

        Raises
        ------
        ParameterError
            For non-finite points, coincident points or a length <= 0.
        """
        a = require_point("p0", p0, "px (column, row)")
        b = require_point("p1", p1, "px (column, row)")
        d = require_positive("length", length)
        dist = float(np.hypot(*(b - a)))
        require(dist > 0.0, "p1", tuple(b), "a point distinct from p0")
        return cls(pixel_size=d / dist, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_points(
        cls, pixels: ArrayLike, world: ArrayLike, width: int = 640, height: int = 480
    ) -> Calibration:
        """Least-squares calibration from reference marks of known position.

        Fits scale, rotation and translation (image rows mapped to −y, as for a
        camera looking down) to two or more non-coincident marks.

        Parameters
        ----------
        pixels : array_like, shape (n, 2)
            Marks' ``(column, row)`` in the image, px.
        world : array_like, shape (n, 2)
            The same marks in the reservoir frame, m.
        width, height : int
            Image size, px.

        Returns
        -------
        Calibration
            With ``center_px`` at the image centre.
        """
        p = require_points("pixels", pixels, dim=2)
        w = require_points("world", world, dim=2)
        require(p.ndim == 2 and p.shape[0] >= 2, "pixels", p, "shape (n, 2) with n >= 2")
        require(w.shape == p.shape, "world", w, f"the shape of pixels {p.shape}")
        # reflect rows, then the map is a complex-linear similarity w = a·z + b
        z = p[:, 0] - 1j * p[:, 1]
        q = w[:, 0] + 1j * w[:, 1]
        zc, qc = z - z.mean(), q - q.mean()
        require(float(np.sum(np.abs(zc) ** 2)) > 0.0, "pixels", p, "at least two distinct marks")
        a = complex(np.vdot(zc, qc) / np.vdot(zc, zc))
        b = q.mean() - a * z.mean()
        center = ((width - 1) / 2.0, (height - 1) / 2.0)
        o = a * (center[0] - 1j * center[1]) + b
        require(abs(a) > 0.0, "world", w, "marks at distinct positions")
        return cls(
            pixel_size=abs(a),
            width=width,
            height=height,
            center_px=center,
            origin=(o.real, o.imag),
            rotation=math.atan2(a.imag, a.real),
        )
