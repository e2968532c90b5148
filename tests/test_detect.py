"""Detector: sub-pixel accuracy on rendered frames, robustness, selection, input errors."""

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.validation import ParameterError
from magcarrier.vision import Detection, DetectorParams, detect, detect_all, detect_stages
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


def _with_faint_discs(img, centres):
    """``img`` with shallow discs (radius 8 px, +15 grey levels: above the threshold, below
    the contrast a particle must have) at ``centres`` (column, row)."""
    disc = np.zeros(img.shape, np.int16)
    for c in centres:
        cv2.circle(disc, c, 8, (15, 15, 15), thickness=-1)
    return np.clip(img + disc, 0, 255).astype(np.uint8)


def test_a_faint_blob_in_the_prediction_window_does_not_stop_reacquisition():
    """A shallow disc near the prediction is a candidate that refines into nothing: the
    whole frame is then searched and the particle found, as if the window had been empty
    (past the three pieces of debris nearer the prediction than the particle)."""
    img, truth = Renderer(RenderConfig(), 1).render([4e-4, 4e-4], 0)
    faint = _with_faint_discs(img, [(60, 400)])
    assert detect(faint, roi=(20, 360, 80, 80)) is None  # the disc alone is no particle
    d = detect(faint, prediction=[60.0, 400.0])
    assert d is not None and np.linalg.norm(d.xy - truth.center_px) < 0.2


@pytest.mark.parametrize("max_candidates", [1, 2])
def test_reacquisition_tries_three_candidates_at_least(max_candidates):
    """With ``max_candidates`` below 3, the whole-frame search after an empty window still
    tries three, as it did before ``max_candidates`` applied there: one shallow disc
    between the prediction and the particle does not hide it."""
    img, truth = Renderer(RenderConfig(), 1).render([4e-4, 4e-4], 0)
    faint = _with_faint_discs(img, [(200, 100)])
    d = detect(faint, DetectorParams(max_candidates=max_candidates), prediction=[60.0, 60.0])
    assert d is not None and np.linalg.norm(d.xy - truth.center_px) < 0.2


@pytest.mark.parametrize("prediction", [(20.0, 20.0), (-30.0, -30.0), (-100.0, -100.0)])
def test_a_prediction_off_the_frame_reacquires_past_the_debris_nearest_it(prediction):
    """Four shallow discs in the corner nearest the prediction, which lies inside the frame
    or off it (then there is no window around it: the whole frame is searched at once):
    the particle is found past them."""
    img, truth = Renderer(RenderConfig(), 1).render([4e-4, 4e-4], 0)
    faint = _with_faint_discs(img, [(30, 30), (70, 30), (30, 70), (110, 30)])
    d = detect(faint, prediction=prediction)
    assert d is not None and np.linalg.norm(d.xy - truth.center_px) < 0.2


def test_with_a_prediction_the_nearest_particle_wins_even_when_only_smoothing_finds_it():
    """In white noise of σ 30, a disc of contrast 60 that only the smoothed residual finds,
    at the prediction, and a brighter one 35 px away that the residual finds: the one at
    the prediction is returned whenever ``detect_all`` finds it at all."""

    def disc(shape, c, r, amp):
        yy, xx = np.mgrid[: shape[0], : shape[1]]
        return amp / (1 + np.exp((np.hypot(xx - c[0], yy - c[1]) - r) / 0.8))

    shape, a, b = (240, 320), (150.3, 120.6), (185.7, 118.2)
    checked = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        img = 100 + disc(shape, a, 8, 60.0) + disc(shape, b, 8, 150.0)
        frame = np.clip(img + rng.normal(0, 30.0, shape), 0, 255).astype(np.uint8)
        if not any(np.hypot(q.x - a[0], q.y - a[1]) < 3 for q in detect_all(frame)):
            continue
        checked += 1
        d = detect(frame, prediction=a)
        assert d is not None and np.hypot(d.x - a[0], d.y - a[1]) < 3
    assert checked >= 3


def test_a_bead_near_the_border_is_tracked_in_its_window():
    """A bead 1.3 radii from the left border, tracked: its blob touches the border, which
    is also the window's edge there, so the window is not taken to cut it and the whole
    frame is not searched (the stages show the window)."""
    trackpy_artificial = pytest.importorskip("trackpy.artificial")
    xy = np.array([0.3 * 10.6 + 10.6 - 0.5, 240.0])
    img = trackpy_artificial.draw_features_brightfield((480, 640), [(xy[1], xy[0])], (10.6, 10.6),
                                                       noise_level=10)  # fmt: skip
    d, stages = detect_stages(img, prediction=xy + 1.0)
    assert d is not None and np.hypot(d.x - xy[0], d.y - xy[1]) < 0.2
    assert stages.colour.shape[0] < 480 and stages.colour.shape[1] < 640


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
