"""Synthetic frames: geometry of the ground truth, determinism, noise, errors."""

import dataclasses

import cv2
import numpy as np
import pytest

from magcarrier.validation import ParameterError
from magcarrier.vision.pixel_calibration import Calibration
from magcarrier.vision.render import RenderConfig, Renderer, render_frame

CLEAN = RenderConfig(noise_std=0.0, n_debris=0, vignetting=0.0, gradient=0.0, shadow_width_px=0.0)


def test_shape_dtype_and_truth():
    cfg = RenderConfig(calibration=Calibration(width=320, height=200))
    frame, truth = render_frame([1e-4, -2e-4], cfg, seed=3)
    assert frame.shape == (200, 320, 3) and frame.dtype == np.uint8
    np.testing.assert_allclose(truth.center_px, cfg.calibration.to_pixels([1e-4, -2e-4]))
    assert truth.radius_px == pytest.approx(50e-6 / cfg.calibration.pixel_size)
    assert truth.visible


def test_deterministic_per_seed_and_frame():
    a, _ = render_frame([0.0, 0.0], seed=1, frame=5)
    b, _ = Renderer(RenderConfig(), 1).render([0.0, 0.0], 5)
    c, _ = render_frame([0.0, 0.0], seed=1, frame=6)
    d, _ = render_frame([0.0, 0.0], seed=2, frame=5)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c) and np.any(a != d)


def test_particle_only_changes_a_patch_around_it():
    r = Renderer(RenderConfig(), 0)
    with_p, truth = r.render([3e-4, 1e-4], 7)
    without, none_truth = r.render(None, 7)
    assert none_truth.position is None and not none_truth.visible
    rows, cols = np.nonzero(np.any(with_p != without, axis=2))
    dist = np.hypot(cols - truth.center_px[0], rows - truth.center_px[1])
    assert dist.max() < truth.radius_px + 6
    assert dist.size > np.pi * truth.radius_px**2  # the whole disk changed


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_polarity_and_subpixel_placement(polarity):
    """The painted disk is radially symmetric about the true sub-pixel centre."""
    cfg = dataclasses.replace(CLEAN, polarity=polarity)
    r = Renderer(cfg, 0)
    pos = np.array([1.234e-4, -0.567e-4])
    img, truth = r.render(pos, 0)
    bg, _ = r.render(None, 0)
    diff = img.astype(float).sum(2) - bg.astype(float).sum(2)
    sign = -1 if polarity == "dark" else 1
    w = np.clip(sign * diff, 0, None)
    v, u = np.indices(w.shape)
    centroid = np.array([(w * u).sum(), (w * v).sum()]) / w.sum()
    np.testing.assert_allclose(centroid, truth.center_px, atol=0.02)
    assert (w > 0.5 * w.max()).sum() == pytest.approx(np.pi * truth.radius_px**2, rel=0.1)


def test_sensor_noise_level():
    r = Renderer(dataclasses.replace(RenderConfig(), noise_std=5.0), 0)
    a = r.render(None, 0)[0].astype(float)
    b = r.render(None, 1)[0].astype(float)
    assert np.std(a - b) == pytest.approx(5.0 * np.sqrt(2), rel=0.1)


def test_shadows_darken_the_side_borders():
    cfg = dataclasses.replace(CLEAN, shadow_width_px=40.0, shadow_strength=0.6)
    img = render_frame(None, cfg)[0].astype(float).mean(2)
    assert img[:, :10].mean() < 0.6 * img[:, 300:340].mean()
    assert img[:, -10:].mean() < 0.6 * img[:, 300:340].mean()


def test_particle_outside_the_frame():
    cfg = RenderConfig()
    _img, truth = render_frame([0.0, 1.68e-3], cfg)  # cut by the top border
    assert not truth.visible
    far, far_truth = render_frame([1.0, 1.0], cfg)
    np.testing.assert_array_equal(far, render_frame(None, cfg)[0])
    assert not far_truth.visible


@pytest.mark.parametrize(
    "kwargs",
    [
        {"polarity": "grey"},
        {"contrast": 0.0},
        {"rim": "thick"},
        {"rim_width": 0.9},
        {"rim_contrast": 1.5},
        {"noise_std": -1.0},
        {"blur_px": 20.0},
        {"vignetting": 1.0},
        {"gradient": -0.1},
        {"n_debris": -1},
        {"debris_max_fraction": 0.0},
        {"shadow_width_px": -1.0},
        {"shadow_strength": 2.0},
        {"background_bgr": (1.0, 2.0)},
        {"particle_tint": (1.0, np.nan, 1.0)},
        {"particle_diameter": 0.0},
        {"calibration": "6.5 um"},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(ParameterError):
        RenderConfig(**kwargs)


def test_bad_render_inputs():
    r = Renderer(RenderConfig(), 0)
    with pytest.raises(ValueError, match="position"):
        r.render([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="position"):
        r.render([np.nan, 0.0])
    with pytest.raises(ValueError, match="frame"):
        r.render([0.0, 0.0], -1)
    with pytest.raises(ValueError, match="seed"):
        Renderer(RenderConfig(), -3)


def test_debris_are_smaller_than_the_particle():
    """Each debris speck (the scene with debris over the same scene without) is smaller."""
    base = {"noise_std": 0.0, "shadow_width_px": 0.0, "blur_px": 0.0}
    clean, _ = Renderer(RenderConfig(n_debris=0, **base), 3).render(None)
    dirty, _ = Renderer(RenderConfig(n_debris=80, **base), 3).render(None)
    ratio = dirty[..., 1].astype(float) / np.maximum(clean[..., 1], 1)
    n, _, stats, _ = cv2.connectedComponentsWithStats((ratio < 0.97).astype(np.uint8))
    areas = stats[1:, cv2.CC_STAT_AREA]
    assert n > 40  # most specks are visible
    r = RenderConfig().radius_px
    assert areas.max() < np.pi * r**2 / 2  # the largest speck: under half the particle's area
