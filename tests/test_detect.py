"""Detector: sub-pixel accuracy on rendered frames, robustness, selection, input errors."""

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.validation import ParameterError
from magcarrier.vision import Detection, DetectorParams, detect, detect_stages
from magcarrier.vision.render import RenderConfig, Renderer

ROI = 1.5e-3  # half-width of the paper's 3 mm x 3 mm region of interest, m


def _errors(cfg, n, seed, params=None):
    """Centre errors (n, 2) px and relative radius errors (n,) over seeded positions."""
    r = Renderer(cfg, seed)
    rng = np.random.default_rng(seed)
    err, rad = [], []
    for k in range(n):
        img, truth = r.render(rng.uniform(-ROI, ROI, 2), k)
        d = detect(img, params)
        assert d is not None, f"frame {k}: particle not found"
        err.append(d.xy - truth.center_px)
        rad.append(d.radius / truth.radius_px - 1.0)
    return np.array(err), np.array(rad)


@pytest.mark.parametrize("noise_std", [3.0, 6.0])
def test_subpixel_accuracy_moderate_noise(noise_std):
    err, rad = _errors(RenderConfig(noise_std=noise_std), 60, seed=int(noise_std))
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) <= 0.1
    assert np.all(np.linalg.norm(err, axis=1) < 1.0)  # debris touching the particle included
    assert np.mean(np.abs(rad) <= 0.02) >= 0.95
    assert abs(np.median(rad)) < 0.005


def test_radius_within_two_percent_without_debris():
    _, rad = _errors(RenderConfig(n_debris=0, noise_std=4.0), 40, seed=11)
    assert np.all(np.abs(rad) <= 0.02)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("rim", ["none", "dark", "bright"])
def test_both_polarities_and_rims(polarity, rim):
    err, rad = _errors(RenderConfig(polarity=polarity, rim=rim), 12, seed=5)
    assert np.all(np.linalg.norm(err, axis=1) < 0.5)
    assert abs(np.median(rad)) <= 0.02


def test_uneven_illumination():
    cfg = RenderConfig(vignetting=0.6, gradient=0.6)
    err, _ = _errors(cfg, 15, seed=8)
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) <= 0.15


DIRTY = RenderConfig(n_debris=100, shadow_width_px=70.0, shadow_strength=0.8)


def test_debris_and_shadows_never_win():
    """Four times the default debris: clusters of specks need the expected size."""
    err, _ = _errors(RenderConfig(shadow_width_px=70.0, shadow_strength=0.8), 20, seed=2)
    assert np.all(np.linalg.norm(err, axis=1) < 1.0)
    params = DetectorParams.for_particle(DIRTY.radius_px)
    err, _ = _errors(DIRTY, 20, seed=2, params=params)
    assert np.all(np.linalg.norm(err, axis=1) < 1.0)


@pytest.mark.parametrize("dirty", [False, True])
def test_missing_particle_gives_none(dirty):
    cfg = DIRTY if dirty else RenderConfig(shadow_width_px=70.0, shadow_strength=0.8)
    params = DetectorParams.for_particle(cfg.radius_px) if dirty else None
    r = Renderer(cfg, 4)
    for k in range(5):
        assert detect(r.render(None, k)[0], params) is None


def test_for_particle_bounds():
    p = DetectorParams.for_particle(10.0, tolerance=0.2)
    assert (p.min_radius_px, p.max_radius_px) == pytest.approx((8.0, 12.0))
    big = DetectorParams.for_particle(20.0)
    assert big.background_scale * 5 >= 6 * 20.0 and big.search_radius_px >= 100.0
    assert DetectorParams.for_particle(7.0, background_scale=16).background_scale == 16
    with pytest.raises(ParameterError, match="tolerance"):
        DetectorParams.for_particle(10.0, tolerance=1.0)


def test_otsu_alone_picks_the_background():
    """Why the robust threshold: Otsu on one small particle splits the background."""
    img, truth = Renderer(RenderConfig(), 0).render([0.0, 0.0], 0)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    _, otsu = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    assert np.count_nonzero(otsu) > 20 * np.pi * truth.radius_px**2
    _, stages = detect_stages(img)
    assert np.count_nonzero(stages.cleaned) * 4 == pytest.approx(
        np.pi * truth.radius_px**2, rel=0.35
    )


def _two_particles():
    r = Renderer(RenderConfig(), 6)
    a, ta = r.render([-6e-4, 2e-4], 0)
    b, tb = r.render([5e-4, -3e-4], 0)
    return np.minimum(a, b), ta.center_px, tb.center_px


def test_prediction_selects_the_nearest_candidate():
    img, ca, cb = _two_particles()
    for target in (ca, cb):
        d = detect(img, prediction=target + np.array([6.0, -4.0]))
        assert np.linalg.norm(d.xy - target) < 0.2


def test_prediction_far_away_reacquires_on_the_whole_frame():
    img, truth = Renderer(RenderConfig(), 1).render([4e-4, 4e-4], 0)
    d = detect(img, prediction=[40.0, 400.0])
    assert np.linalg.norm(d.xy - truth.center_px) < 0.2


def test_a_faint_blob_in_the_prediction_window_does_not_stop_reacquisition():
    """A shallow disc near the prediction (15 grey levels: above the threshold, below the
    contrast a particle must have) is a candidate that refines into nothing: the whole
    frame is then searched and the particle found, as if the window had been empty."""
    img, truth = Renderer(RenderConfig(), 1).render([4e-4, 4e-4], 0)
    disc = np.zeros(img.shape, np.int16)
    cv2.circle(disc, (60, 400), 8, (15, 15, 15), thickness=-1)
    faint = np.clip(img + disc, 0, 255).astype(np.uint8)
    assert detect(faint, roi=(20, 360, 80, 80)) is None  # the disc alone is no particle
    d = detect(faint, prediction=[60.0, 400.0])
    assert d is not None and np.linalg.norm(d.xy - truth.center_px) < 0.2


def test_prediction_window_gives_the_full_frame_answer():
    img, truth = Renderer(RenderConfig(), 1).render([1e-4, -2e-4], 3)
    full = detect(img)
    near = detect(img, prediction=truth.center_px + np.array([10.0, 10.0]))
    np.testing.assert_allclose(near.xy, full.xy, atol=0.02)


def test_roi():
    img, truth = Renderer(RenderConfig(), 1).render([-5e-4, 0.0], 0)
    u, v = truth.center_px.astype(int)
    assert detect(img, roi=(u + 30, 100, 200, 200)) is None
    d = detect(img, roi=(u - 50, v - 50, 100, 100))
    assert np.linalg.norm(d.xy - truth.center_px) < 0.2


def test_grey_and_uint16_frames_agree():
    img, _truth = Renderer(RenderConfig(), 2).render([2e-4, 3e-4], 0)
    ref = detect(img)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    for f in (grey, grey[..., None], grey.astype(np.uint16) * 257, img.astype(np.uint16) * 16):
        d = detect(f)
        assert np.linalg.norm(d.xy - ref.xy) < 0.05
        assert d.radius == pytest.approx(ref.radius, rel=0.01)


def test_forced_polarity():
    img, truth = Renderer(RenderConfig(n_debris=0), 2).render([0.0, 0.0], 0)
    assert detect(img, polarity="bright") is None
    d = detect(img, polarity="dark")
    assert np.linalg.norm(d.xy - truth.center_px) < 0.2
    assert d.contrast < 0 and 0 < d.quality <= 1


def test_fixed_threshold_and_pixel_level_mode():
    img, truth = Renderer(RenderConfig(), 2).render([0.0, 0.0], 0)
    d = detect(img, DetectorParams(threshold=25.0, subpixel=False))
    assert isinstance(d, Detection)
    assert np.linalg.norm(d.xy - truth.center_px) < 1.0
    assert d.radius == pytest.approx(truth.radius_px, rel=0.25)


def test_stages_for_fig11():
    img, _ = Renderer(RenderConfig(), 0).render([0.0, 0.0], 0)
    det, st = detect_stages(img)
    assert st.colour.shape == img.shape and st.grey.shape == img.shape[:2]
    assert st.binary.shape == st.cleaned.shape == (240, 320)
    assert st.residual.dtype == np.uint8 and st.offset == (0, 0)
    assert det is not None


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((48, 64), np.float32),
        np.full((48, 64), np.nan),
        np.zeros((0, 0), np.uint8),
        np.zeros((48, 64, 2), np.uint8),
        np.zeros((48, 64, 3, 1), np.uint8),
        np.zeros((4, 4), np.uint8),
        np.zeros((48, 64), np.int32),
        [[0, 1], [2, 3]],
    ],
)
def test_bad_frames(frame):
    with pytest.raises(ParameterError, match="frame"):
        detect(frame)


def test_nan_float_frame_message():
    with pytest.raises(ValueError, match="NaN"):
        detect(np.full((48, 64), np.nan))


def test_bad_roi_and_prediction():
    img = np.full((48, 64), 128, np.uint8)
    with pytest.raises(ValueError, match="roi"):
        detect(img, roi=(50, 0, 30, 30))
    with pytest.raises(ValueError, match="roi"):
        detect(img, roi=(0, 0, 30))
    for fractional in ((1.5, 0, 30, 30), (0, 0, 30.0, 30)):  # not cut to whole pixels silently
        with pytest.raises(ValueError, match=r"roi = .* an integer"):
            detect(img, roi=fractional)
    with pytest.raises(ValueError, match="prediction"):
        detect(img, prediction=[np.nan, 1.0])
    with pytest.raises(ValueError, match="polarity"):
        detect(img, polarity="grey")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"polarity": "both"},
        {"threshold": "otsu"},
        {"threshold": -3.0},
        {"k_mad": 0.0},
        {"min_radius_px": 0.5},
        {"min_radius_px": 10.0, "max_radius_px": 5.0},
        {"min_fill": 0.0},
        {"search_radius_px": 0.0},
        {"background_scale": 0},
        {"min_snr": -1.0},
    ],
)
def test_bad_params(kwargs):
    with pytest.raises(ParameterError):
        DetectorParams(**kwargs)


def test_blank_frame_gives_none():
    assert detect(np.full((120, 160, 3), 90, np.uint8)) is None


def test_config_variants_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DetectorParams().k_mad = 3.0  # type: ignore[misc]


def test_detection_errors_over_seeded_positions():
    from magcarrier.vision.accuracy import detection_errors

    res = detection_errors(RenderConfig(), n=8, seed=3)
    assert res.errors_px.shape == (8, 2) and res.found.all()
    assert res.rms_px <= 0.1 and np.all(np.abs(res.positions) <= 1.5e-3)
    assert np.all(res.times_s > 0)
    with pytest.raises(ParameterError, match="n"):
        detection_errors(n=0)
    with pytest.raises(ParameterError, match="half_width"):
        detection_errors(n=1, half_width=0.0)


@pytest.mark.slow
@settings(max_examples=20)
@given(dx=st.integers(0, 40), dy=st.integers(0, 40), seed=st.integers(0, 3))
def test_translation_equivariance(dx, dy, seed):
    """Cropping the frame by (dx, dy) shifts the detection by exactly that."""
    img, _ = Renderer(RenderConfig(), seed).render([2e-4, -1e-4], 0)
    ref = detect(img)
    d = detect(img[dy:, dx:])
    np.testing.assert_allclose(d.xy, ref.xy - [dx, dy], atol=0.05)
    assert d.radius == pytest.approx(ref.radius, rel=0.01)


@pytest.mark.parametrize("where", [[0.0, 0.0], [-1.45e-3, 1.45e-3], [1.5e-3, -1.5e-3]])
def test_window_conversion_matches_the_whole_frame(where):
    """Around a prediction only a region of a BGR frame is converted to grey: the same answer
    (stages included) as a frame converted as a whole beforehand."""
    img, truth = Renderer(RenderConfig(), 4).render(where, 1)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    for offset in ([0.0, 0.0], [30.0, -25.0]):  # the particle near the search window's edge
        pred = truth.center_px + offset
        (d, s), (g, t) = detect_stages(img, prediction=pred), detect_stages(grey, prediction=pred)
        np.testing.assert_allclose([d.x, d.y, d.radius], [g.x, g.y, g.radius], rtol=0, atol=1e-9)
        assert np.linalg.norm(d.xy - truth.center_px) < 0.2
        np.testing.assert_array_equal(s.grey, t.grey)
        np.testing.assert_array_equal(s.cleaned, t.cleaned)
        assert s.offset == t.offset
