"""Synthetic microscope frames: the 100 µm particle seen through the USB microscope.

Also the simulated rig's camera, so it is fast (well under a few ms per 640×480
frame): everything static — uneven illumination, debris smaller than the
particle, the meniscus shadows along the left and right image borders, optical
blur — is precomputed once per ``(config, seed)`` by :class:`Renderer`; each
frame then adds sensor noise (a shifted window of a precomputed noise bank, so
no full-frame random draw per frame) and paints the particle in a small patch.

Particle model (radially symmetric, transmittance multiplying the background):
a disk of radius ``R`` whose level differs from the background by
``contrast`` (darker for ``polarity="dark"``, brighter for ``"bright"``), with an
optional rim (annulus ``R - rim_width ≤ r < R``, darker or brighter than the
body), blurred by the optics (Gaussian ``blur_px``, plus the pixel's box
response), sampled at pixel centres. Edges use the erf profile of a blurred
straight edge (bias ≈ σ²/2R ≈ 0.04 px at the defaults). The truth returned with
each frame is the particle's geometric centre and edge radius ``R``.

The meniscus at the reservoir wall (±5 mm) lies outside the default 4.48 mm ×
3.36 mm field of view; its shadow is drawn where the paper's Fig 11 shows
shadows, along the image borders — the left and right ones, which lie outside
the 3 mm ROI (the top and bottom borders are only 0.18 mm from the ROI).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erfc

from magcarrier.validation import require, require_in_range, require_int, require_positive
from magcarrier.vision.pixel_calibration import PARTICLE_DIAMETER, Calibration, require_point

__all__ = ["FrameTruth", "RenderConfig", "Renderer", "render_frame"]

_NOISE_BANK = 4  # precomputed noise fields per renderer
_NOISE_PAD = 32  # random window offsets in [0, _NOISE_PAD) px


@dataclass(frozen=True)
class RenderConfig:
    """Appearance of the synthetic microscope frames.

    Parameters
    ----------
    calibration : Calibration
        Pixel size, image size and pose of the camera (default 7.0 µm/px, 640×480).
    particle_diameter : float
        Particle diameter, m.
    polarity : {"dark", "bright"}
        Whether the particle body shows darker or brighter than the background.
    contrast : float
        Relative change of brightness of the body, in (0, 1].
    rim : {"none", "dark", "bright"}
        Optional rim at the particle's periphery.
    rim_width : float
        Rim width as a fraction of the radius, in (0, 0.6].
    rim_contrast : float
        Relative brightness change of the rim, in (0, 1]: a rim of the body's
        polarity is that much darker (brighter) than the body, one of the other
        polarity is that much brighter (darker) than the background.
    noise_std : float
        Sensor noise standard deviation, grey levels (0–255 scale), >= 0.
    blur_px : float
        Optical blur (Gaussian σ), px, >= 0.
    vignetting : float
        Relative brightness drop from the centre to the corners, in [0, 0.9].
    gradient : float
        Relative brightness change across the image along a seeded direction, in [0, 0.9].
    n_debris : int
        Number of debris specks (all smaller than the particle).
    debris_max_fraction : float
        Largest debris diameter as a fraction of the particle diameter, in (0, 0.9].
    shadow_width_px : float
        Mean width of the meniscus shadow bands along the left and right borders, px
        (0 disables them).
    shadow_strength : float
        Darkening inside the shadow bands, in [0, 1].
    background_bgr : tuple of float
        Background brightness at the image centre, BGR grey levels.
    particle_tint : tuple of float
        Per-channel (BGR) scaling of the particle's contrast (iron-oxide PLA is
        reddish: it darkens blue and green more than red).
    """

    calibration: Calibration = field(default_factory=Calibration)
    particle_diameter: float = PARTICLE_DIAMETER
    polarity: str = "dark"
    contrast: float = 0.55
    rim: str = "none"
    rim_width: float = 0.3
    rim_contrast: float = 0.3
    noise_std: float = 3.0
    blur_px: float = 0.7
    vignetting: float = 0.25
    gradient: float = 0.15
    n_debris: int = 25
    debris_max_fraction: float = 0.45
    shadow_width_px: float = 40.0
    shadow_strength: float = 0.6
    background_bgr: tuple[float, float, float] = (140.0, 152.0, 162.0)
    particle_tint: tuple[float, float, float] = (1.0, 0.95, 0.7)

    def __post_init__(self) -> None:
        require(
            isinstance(self.calibration, Calibration),
            "calibration",
            self.calibration,
            "a Calibration",
        )
        require_positive("particle_diameter", self.particle_diameter)
        require(
            self.polarity in ("dark", "bright"), "polarity", self.polarity, "'dark' or 'bright'"
        )
        require_in_range("contrast", self.contrast, 0.0, 1.0, lo_open=True)
        require(
            self.rim in ("none", "dark", "bright"), "rim", self.rim, "'none', 'dark' or 'bright'"
        )
        require_in_range("rim_width", self.rim_width, 0.0, 0.6, lo_open=True)
        require_in_range("rim_contrast", self.rim_contrast, 0.0, 1.0, lo_open=True)
        require_positive("noise_std", self.noise_std, allow_zero=True)
        require_in_range("blur_px", self.blur_px, 0.0, 10.0)
        require_in_range("vignetting", self.vignetting, 0.0, 0.9)
        require_in_range("gradient", self.gradient, 0.0, 0.9)
        require_int("n_debris", self.n_debris, minimum=0, maximum=10_000)
        require_in_range("debris_max_fraction", self.debris_max_fraction, 0.0, 0.9, lo_open=True)
        require_in_range("shadow_width_px", self.shadow_width_px, 0.0, 1e4)
        require_in_range("shadow_strength", self.shadow_strength, 0.0, 1.0)
        for name in ("background_bgr", "particle_tint"):
            v = np.asarray(getattr(self, name), dtype=float)
            ok = v.shape == (3,) and bool(np.all(np.isfinite(v))) and bool(np.all(v >= 0))
            require(ok, name, v, "3 finite values >= 0 (B, G, R)")
            object.__setattr__(self, name, tuple(float(c) for c in v))

    @property
    def radius_px(self) -> float:
        """Particle radius in pixels."""
        return self.particle_diameter / 2.0 / self.calibration.pixel_size


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one rendered frame.

    Parameters
    ----------
    position : ndarray of shape (2,) or None
        Particle centre in the reservoir frame, m (``None``: no particle).
    center_px : ndarray of shape (2,) or None
        Particle centre ``(column, row)``, px.
    radius_px : float
        Particle edge radius, px.
    visible : bool
        Whether the whole particle lies inside the frame.
    """

    position: NDArray[np.float64] | None
    center_px: NDArray[np.float64] | None
    radius_px: float
    visible: bool


class Renderer:
    """Renders frames of one static scene (illumination, debris, shadows, noise bank).

    Parameters
    ----------
    config : RenderConfig
        Appearance.
    seed : int
        Seed of the static scene and of the noise bank.
    """

    def __init__(self, config: RenderConfig | None = None, seed: int = 0) -> None:
        self.config = config if config is not None else RenderConfig()
        self.seed = require_int("seed", seed, minimum=0)
        cal = self.config.calibration
        self.shape = (cal.height, cal.width)
        rng = np.random.default_rng([self.seed, 0x5EED])
        self._bg = self._background(rng)  # float32 (H, W, 3)
        self._bg_u8 = np.clip(np.rint(self._bg), 0, 255).astype(np.uint8)
        self._noise = None
        if self.config.noise_std > 0:
            h, w = self.shape
            bank = rng.standard_normal((_NOISE_BANK, h + _NOISE_PAD, w + _NOISE_PAD, 3), np.float32)
            self._noise = np.rint(bank * self.config.noise_std).astype(np.int16)
        s = self.config.blur_px
        self._edge_sigma = float(np.sqrt(s * s + 1.0 / 12.0))  # optics + pixel box

    # -- static scene ------------------------------------------------------------------
    def _background(self, rng: np.random.Generator) -> NDArray[np.float32]:
        c = self.config
        h, w = self.shape
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        un, vn = (u - (w - 1) / 2) / (w / 2), (v - (h - 1) / 2) / (h / 2)
        rho2 = (un**2 + vn**2) / 2.0
        phi = rng.uniform(0, 2 * np.pi)
        illum = 1.0 - c.vignetting * rho2 + 0.5 * c.gradient * (np.cos(phi) * un + np.sin(phi) * vn)
        blotch = rng.normal(0, 0.02, (6, 8)).astype(np.float32)
        illum += cv2.resize(blotch, (w, h), interpolation=cv2.INTER_CUBIC)
        # meniscus shadows: dark, soft bands of wavy width along the left and right borders
        if c.shadow_width_px > 0 and c.shadow_strength > 0:
            for side in (0, 1):
                wave = cv2.resize(
                    rng.normal(0, 0.25, (5, 1)).astype(np.float32),
                    (1, h),
                    interpolation=cv2.INTER_CUBIC,
                )[:, 0]
                depth = c.shadow_width_px * (1.0 + wave)[:, None]
                dist = u if side == 0 else (w - 1) - u
                illum *= 1.0 - c.shadow_strength * 0.5 * erfc((dist - depth) / 8.0)
        img = illum[..., None] * np.asarray(c.background_bgr, np.float32)
        # debris: small dark specks, a few faintly elongated
        r_max = c.debris_max_fraction * c.radius_px
        for _ in range(c.n_debris):
            x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
            a = rng.uniform(0.6, max(r_max, 0.7))
            b = a * rng.uniform(0.5, 1.0)
            th = rng.uniform(0, np.pi)
            k = int(np.ceil(a + 3))
            ys, xs = (
                slice(max(0, int(y0) - k), min(h, int(y0) + k + 1)),
                slice(max(0, int(x0) - k), min(w, int(x0) + k + 1)),
            )
            du, dv = u[ys, xs] - x0, v[ys, xs] - y0
            p = (du * np.cos(th) + dv * np.sin(th)) / a
            q = (-du * np.sin(th) + dv * np.cos(th)) / b
            inside = 0.5 * erfc((np.sqrt(p * p + q * q) - 1.0) * min(a, b) / 0.7)
            img[ys, xs] *= (1.0 - rng.uniform(0.2, 0.6) * inside)[..., None]
        if c.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), c.blur_px)
        return img.astype(np.float32)

    # -- per frame ---------------------------------------------------------------------
    def render(
        self, position: ArrayLike | None, frame: int = 0
    ) -> tuple[NDArray[np.uint8], FrameTruth]:
        """Render one frame.

        Parameters
        ----------
        position : array_like of shape (2,) or None
            Particle centre in the reservoir frame, m; ``None`` renders no particle.
        frame : int
            Frame index: selects the sensor-noise realisation (seeded with ``seed``).

        Returns
        -------
        frame : ndarray of uint8, shape (H, W, 3)
            BGR image.
        truth : FrameTruth
            The particle's true centre and radius.
        """
        k = require_int("frame", frame, minimum=0)
        c = self.config
        h, w = self.shape
        rng = np.random.default_rng([self.seed, k])
        if self._noise is not None:
            b, oy, ox = (
                rng.integers(_NOISE_BANK),
                rng.integers(_NOISE_PAD),
                rng.integers(_NOISE_PAD),
            )
            noise = self._noise[b, oy : oy + h, ox : ox + w]
            out = cv2.add(self._bg_u8, noise, dtype=cv2.CV_8U)
        else:
            noise = None
            out = self._bg_u8.copy()
        radius = c.radius_px
        if position is None:
            return out, FrameTruth(None, None, radius, False)
        pos = require_point("position", position, "metres or None")
        cu, cv = c.calibration.to_pixels(pos)
        visible = bool(radius <= cu <= w - 1 - radius and radius <= cv <= h - 1 - radius)
        half = int(np.ceil(radius + 4.0 * self._edge_sigma + 1))
        u0, u1 = max(0, int(np.floor(cu)) - half), min(w, int(np.floor(cu)) + half + 2)
        v0, v1 = max(0, int(np.floor(cv)) - half), min(h, int(np.floor(cv)) + half + 2)
        truth = FrameTruth(pos, np.array([cu, cv]), radius, visible)
        if u0 >= u1 or v0 >= v1:
            return out, truth
        vv, uu = np.mgrid[v0:v1, u0:u1]
        r = np.hypot(uu - cu, vv - cv)
        t = self._transmittance(r)  # (h, w, 3)
        patch = self._bg[v0:v1, u0:u1] * t
        if noise is not None:
            patch += noise[v0:v1, u0:u1]
        out[v0:v1, u0:u1] = np.clip(np.rint(patch), 0, 255).astype(np.uint8)
        return out, truth

    def _transmittance(self, r: NDArray[np.float64]) -> NDArray[np.float32]:
        """Per-channel multiplier of the background at distances ``r`` px from the centre."""
        c = self.config
        radius, s = c.radius_px, self._edge_sigma
        sign = -1.0 if c.polarity == "dark" else 1.0
        body = sign * c.contrast

        def step(r0: float) -> NDArray[np.float64]:
            return 0.5 * erfc((r - r0) / (np.sqrt(2.0) * s))

        if c.rim == "none":
            level = body * step(radius)
        else:
            rim = (-1.0 if c.rim == "dark" else 1.0) * c.rim_contrast
            if (rim < 0) == (body < 0):  # same sign as the body: the rim adds to it
                rim = float(np.clip(rim + body, -0.95, 2.0))
            level = rim * step(radius) + (body - rim) * step(radius * (1.0 - c.rim_width))
        tint = np.asarray(c.particle_tint)
        return (1.0 + level[..., None] * tint).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _renderer(config: RenderConfig, seed: int) -> Renderer:
    return Renderer(config, seed)


def render_frame(
    position: ArrayLike | None,
    config: RenderConfig | None = None,
    seed: int = 0,
    frame: int = 0,
) -> tuple[NDArray[np.uint8], FrameTruth]:
    """Render one synthetic microscope frame (cached static scene per ``(config, seed)``).

    Parameters
    ----------
    position : array_like of shape (2,) or None
        Particle centre in the reservoir frame, m (``None``: no particle in view).
    config : RenderConfig, optional
        Appearance and camera; default :class:`RenderConfig()`.
    seed : int
        Seed of the static scene (illumination, debris, shadows, noise bank).
    frame : int
        Frame index, selects the noise realisation.

    Returns
    -------
    frame : ndarray of uint8, shape (H, W, 3)
        BGR image.
    truth : FrameTruth
        Ground truth (centre in px and m, radius in px).
    """
    return _renderer(config if config is not None else RenderConfig(), seed).render(position, frame)
