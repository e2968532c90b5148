"""Detector on frames we did not draw: trackpy's artificial brightfield particles and the
real brightfield frames shipped in ``data/brightfield`` (skipped when absent)."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.validation import ParameterError
from magcarrier.vision.detect import (
    APPEARANCES,
    DetectorParams,
    _without_impulses,  # the impulse check, to rule it out
    detect,
    detect_all,
)
from magcarrier.vision.perturb import shifted, with_impulses, with_white_noise
from magcarrier.vision.real_frames import (
    REAL_NOMINAL_RADIUS_PX,
    default_frames_dir,
    load_frames,
    match_tracks,
    real_frames_study,
)

trackpy_artificial = pytest.importorskip("trackpy.artificial")

FRAMES = default_frames_dir()
needs_real = pytest.mark.skipif(not FRAMES.is_dir(), reason=f"{FRAMES} absent")


def _tp_frames(n, radius, seed, k=1, shape=(480, 640)):
    """trackpy-drawn brightfield frames: (image, truth (k, 2) as (column, row), noise)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = 3 * radius + 2
        xy = np.column_stack([rng.uniform(m, shape[1] - m, k), rng.uniform(m, shape[0] - m, k)])
        if k > 1:  # keep them apart: a grid with jitter
            cols = np.linspace(m + 10, shape[1] - m - 10, k)
            xy = np.column_stack([cols + rng.uniform(-5, 5, k), rng.uniform(m, shape[0] - m, k)])
        noise = int(rng.integers(5, 31))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            img = trackpy_artificial.draw_features_brightfield(
                shape, [(y, x) for x, y in xy], (radius, radius), noise_level=noise
            )
        out.append((img, xy, noise))
    return out


@pytest.mark.parametrize("radius", [7.3, 10.6, 14.2])
def test_trackpy_brightfield_centre_and_radius(radius):
    """Centre RMS <= 0.1 px, radius within 5 % of the drawn outer edge of the dark ring."""
    err, rel = [], []
    for img, xy, _ in _tp_frames(15, radius, seed=int(radius * 10)):
        d = detect(img)
        assert d is not None
        assert d.appearance == "ring"
        err.append(d.xy - xy[0])
        rel.append(d.radius / radius - 1.0)
    err, rel = np.array(err), np.array(rel)
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) <= 0.1
    assert np.all(np.abs(rel) <= 0.05), rel


def test_trackpy_brightfield_detect_all_finds_every_particle():
    for img, xy, _ in _tp_frames(4, 10.6, seed=3, k=4):
        dets = detect_all(img)
        assert len(dets) == 4
        found = np.array([[d.x, d.y] for d in dets])
        dist = np.linalg.norm(found[:, None] - xy[None], axis=-1).min(axis=0)
        assert np.all(dist < 0.3)
        q = [d.quality for d in dets]
        assert q == sorted(q, reverse=True)
        assert all(0 < v <= 1 for v in q)


def test_detect_all_on_a_blank_frame_is_empty():
    rng = np.random.default_rng(0)
    img = (128 + rng.normal(0, 3, (480, 640))).clip(0, 255).astype(np.uint8)
    assert detect_all(img) == []
    assert detect(img) is None


def test_detect_all_window_only_sees_the_window():
    img, xy, _ = _tp_frames(1, 10.6, seed=5, k=4)[0]
    dets = detect_all(img, prediction=xy[1] + 1.0)
    assert len(dets) == 1
    assert np.hypot(dets[0].x - xy[1, 0], dets[0].y - xy[1, 1]) < 0.3


def test_appearance_option_changes_the_edge_measured():
    img = _tp_frames(1, 10.6, seed=7)[0][0]
    ring = detect(img, DetectorParams(appearance="ring"))
    halo = detect(img, DetectorParams(appearance="halo"))
    disk = detect(img, DetectorParams(appearance="bright"))
    assert ring is not None and halo is not None
    assert ring.appearance == "ring" and halo.appearance == "halo"
    # a halo's edge lies inside the band's outer edge; the bright disk is the core only
    assert halo.radius < 0.97 * ring.radius
    assert disk is None or disk.radius < ring.radius


@pytest.mark.parametrize("bad", ["grey", "", "Ring"])
def test_bad_appearance(bad):
    with pytest.raises(ParameterError, match="appearance"):
        DetectorParams(appearance=bad)
    assert bad not in APPEARANCES


def test_bad_max_candidates():
    with pytest.raises(ParameterError, match="max_candidates"):
        DetectorParams(max_candidates=0)


def test_load_frames_missing_folder(tmp_path):
    assert load_frames(tmp_path / "nope") == ([], [])
    assert load_frames(None) == ([], [])
    res = real_frames_study(tmp_path / "nope", reference=False)
    assert not res.ran and "no frames" in res.message


@pytest.fixture(scope="module")
def real():
    return real_frames_study(FRAMES, reference=True)


@pytest.mark.slow
@needs_real
def test_real_frames_every_particle_in_every_frame(real):
    n_t, n_f = real.tracks.shape[:2]
    assert n_t == 5 and n_f == 25
    assert real.found_all
    assert all(len(d) == n_t for d in real.detections)  # no debris, no duplicates
    assert real.losses == 0 and real.switches == 0
    assert set(real.appearance) == {"halo"}


@pytest.mark.slow
@needs_real
def test_real_frames_trackpy_reference_finds_the_same_particles(real):
    """trackpy's own locate + link (nothing of ours as a seed): the same five particles,
    paired one to one with ours, within a particle radius in every frame."""
    assert real.trackpy.shape == (5, 25, 2) and np.all(np.isfinite(real.trackpy))
    assert sorted(real.pairs.tolist()) == [0, 1, 2, 3, 4]
    dist = np.linalg.norm(real.offsets(), axis=-1)
    assert dist.shape == (5, 25) and dist.max() < REAL_NOMINAL_RADIUS_PX / 2
    assert real.trackpy_ms.shape == (25,)


def test_match_tracks_pairs_each_once_and_leaves_the_far_alone():
    a = np.zeros((3, 4, 2))
    a[:, :, 0] = np.array([[0.0], [50.0], [100.0]])
    b = a[[2, 0]] + 0.5  # a's tracks 2 and 0, shifted; none near track 1
    b[0, 1] = np.nan
    assert match_tracks(a, b, 3.0).tolist() == [1, -1, 0]
    assert match_tracks(a, b, 0.1).tolist() == [-1, -1, -1]
    with pytest.raises(ParameterError, match="max_distance"):
        match_tracks(a, b, 0.0)


@pytest.mark.slow
@needs_real
def test_real_frames_radius_near_nominal_and_steady(real):
    """The population's median radius within 10 % of the nominal; each particle steady.

    (One bead of the five is measured +10 % and shows a larger core and fringe alike: the
    beads are not all the nominal size; the nominal is a population value.)"""
    rad = real.radii[np.isfinite(real.radii)]
    assert abs(np.median(rad) / REAL_NOMINAL_RADIUS_PX - 1) <= 0.10
    assert np.all(np.abs(np.nanmedian(real.radii, axis=1) / REAL_NOMINAL_RADIUS_PX - 1) <= 0.15)
    assert np.all(real.radius_spread() <= 0.03)


# -- frames of another camera or folder: what the study must do with them --------------------


def _disc_frame(shape=(240, 320), centre=(150.3, 110.7), radius=8.0, contrast=60.0, seed=0):
    """A flat-background frame with one blurred bright disc; float grey levels."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    d = np.hypot(xx - centre[0], yy - centre[1])
    disc = contrast / (1.0 + np.exp((d - radius) / 0.8))
    return 100.0 + disc + rng.normal(0.0, 2.0, shape)


def test_a_deep_frame_keeps_its_contrast_despite_hot_pixels_and_an_offset():
    """A uint16 frame is mapped to 8 bits between robust ends: a hot pixel at full scale and
    a camera's black-level offset find the disc where the same frame in 8 bits does, to
    within the 8-bit rounding of the segmentation."""
    f8 = _disc_frame()
    ref = detect(np.clip(f8, 0, 255).astype(np.uint8))
    assert ref is not None
    deep = (f8 * 16 + 30000).astype(np.uint16)
    deep[5, 5] = 65535  # one hot pixel
    deep[7, 9] = 0  # one dead pixel
    got = detect(deep)
    assert got is not None
    assert np.hypot(got.x - ref.x, got.y - ref.y) < 0.1
    assert abs(got.radius - ref.radius) < 0.1
    assert np.hypot(got.x - 150.3, got.y - 110.7) < 0.2


@needs_real
def test_settings_for_the_nominal_radius_find_every_real_bead():
    """The segmented blob of a defocused bead holds its fringe (about 1.6 radii): a range
    of ±30 % about the nominal radius still finds every bead, as the defaults do."""
    _, frames = load_frames(FRAMES, limit=3)
    p = DetectorParams.for_particle(REAL_NOMINAL_RADIUS_PX)
    for f in frames:
        wide, narrow = detect_all(f), detect_all(f, p)
        assert len(narrow) == len(wide) == 5
        for d in narrow:
            assert p.min_radius_px <= d.radius <= p.max_radius_px


def test_a_folder_without_particles_is_a_study_that_found_nothing(tmp_path):
    cv2 = pytest.importorskip("cv2")
    for k in (1, 2, 10):
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), np.full((96, 128), 128, np.uint8))
    res = real_frames_study(tmp_path, reference=True)
    assert res.ran and res.names == ["frame1.png", "frame2.png", "frame10.png"]  # by number
    assert res.tracks.shape == (0, 3, 2) and res.trackpy.shape == (0, 3, 2)
    assert not res.found_all  # nothing tracked is not "every particle found"
    from magcarrier.reporting.sections.vision import _real_notes, _real_rows

    (row,) = _real_rows(res, None)  # the report says so, instead of failing on no radii
    assert row.ours == "0 × 3" and "no particle found in the first frame" in row.note
    assert "found no particle" in _real_notes(res, None)


def test_load_frames_refuses_an_unreadable_or_odd_sized_frame(tmp_path):
    cv2 = pytest.importorskip("cv2")
    cv2.imwrite(str(tmp_path / "a1.png"), np.zeros((20, 30), np.uint8))
    (tmp_path / "a2.png").write_bytes(b"not an image")
    with pytest.raises(ParameterError, match=r"a2\.png is not one") as err:
        load_frames(tmp_path)
    assert err.value.name == "folder"
    (tmp_path / "a2.png").unlink()
    cv2.imwrite(str(tmp_path / "a3.jpeg"), np.zeros((21, 30), np.uint8))
    with pytest.raises(ParameterError, match=r"a3.jpeg is 30x21 px, a1.png 30x20 px"):
        load_frames(tmp_path)
    with pytest.raises(ParameterError, match="limit"):
        load_frames(tmp_path, limit=-1)


def test_trackpy_options_are_checked_and_passed_on(tmp_path):
    with pytest.raises(ParameterError, match="trackpy_options") as err:
        real_frames_study(tmp_path, trackpy_options={"diam": 9})
    assert err.value.value == ["diam"]


@needs_real
def test_a_study_of_frames_elsewhere_names_their_folder_and_reads_its_own_options(tmp_path):
    """The report names the folder the frames came from, not the shipped sequence; the
    reference runs with the options given (a larger minmass keeps fewer features)."""
    import shutil

    from magcarrier.reporting.sections.vision import _real_notes, _source

    for name in sorted(p.name for p in FRAMES.glob("*.png"))[:3]:
        shutil.copy(FRAMES / name, tmp_path / name)
    res = real_frames_study(tmp_path, trackpy_options={"minmass": 1e9})
    assert res.found_all and res.trackpy.shape == (0, 3, 2)
    assert (res.pairs == -1).all()
    assert _source(res) == f"{tmp_path.name}/" and "trackpy-examples" not in _real_notes(res, None)
    shipped = real_frames_study(FRAMES, limit=2, reference=False)
    assert _source(shipped) == "trackpy-examples"


@needs_real
@pytest.mark.parametrize("sigma", [15.0, 20.0])
def test_white_sensor_noise_that_averages_out_over_a_bead_does_not_hide_it(sigma):
    """White noise of σ grey levels per pixel on a real frame: a bead's mean contrast (about
    100 levels over some 150 pixels) is judged against the noise at its own scale, so the
    beads stay found (trackpy finds them too), near where the clean frame has them."""
    _, frames = load_frames(FRAMES, limit=1)
    clean = detect_all(frames[0])
    rng = np.random.default_rng(int(sigma))
    noisy = with_white_noise(frames[0], sigma, rng)
    got = detect_all(noisy)
    assert len(got) >= len(clean) - 1 and len(got) <= len(clean)
    for d in got:
        assert min(np.hypot(d.x - c.x, d.y - c.y) for c in clean) < 1.0


@needs_real
@pytest.mark.parametrize("sigma", [25.0, 30.0])
def test_heavy_white_noise_does_not_break_a_bead_into_specks(sigma):
    """White noise of σ 25 and 30 grey levels per pixel on ten real frames (the beads'
    cores are about 100 levels above the background): the residual alone breaks a bead
    into specks smaller than a particle (41 and 19 of 50 beads found); the residual
    smoothed at a particle's scale keeps it whole. At least 45 of the 50 beads, each
    within 2.5 px (a third of a radius) of where the clean frame has it, and nothing
    else. The noise hides the fringe, so a bead reads as a bright disk, whose centre is its
    core's: in these beads up to 2 px from the fringe's, which the clean frame gives. (From
    σ ≈ 35 the clipped noise counts as impulses and the frame is median-filtered first,
    which the frames here are not: checked.)"""
    _, frames = load_frames(FRAMES, limit=10)
    rng = np.random.default_rng(int(sigma))
    found = total = 0
    for f in frames[::2] + frames[1::2]:
        clean = np.array([[d.x, d.y] for d in detect_all(f)])
        noisy = with_white_noise(f, sigma, rng)
        assert _without_impulses(noisy) is noisy
        got = np.array([[d.x, d.y] for d in detect_all(noisy)]).reshape(-1, 2)
        total += len(clean)
        for q in got:  # each is one of the beads
            assert np.hypot(*(clean - q).T).min() < 2.5
        found += len(got)
    assert total == 50 and found >= 45


@needs_real
def test_centres_follow_a_sub_pixel_shift_of_a_real_frame_as_trackpy_s_ring_fit_does():
    """Two real frames shifted by known sub-pixel amounts (cubic spline, scipy): each
    bead's centre moves by the shift, to 0.05 px (median) and 0.15 px at most. trackpy's
    ``locate_brightfield_ring`` on the same frames is the reference (0.016 px, 0.12 px at
    most on six frames); a fringe centre from 24 angular sectors of 0.5 px bins followed
    the shift to 0.13 px (0.37 px at most)."""
    trackpy = pytest.importorskip("trackpy")
    _, frames = load_frames(FRAMES, limit=2)
    ours, ring = [], []
    with warnings.catch_warnings():  # pandas deprecations inside trackpy
        warnings.simplefilter("ignore")
        _shifted_centres(frames, trackpy, ours, ring)
    assert len(ours) == 40
    assert np.median(ours) <= 0.05 and max(ours) <= 0.15
    assert np.median(ours) <= 3 * np.median(ring) + 0.01  # beside the reference, same frames


def _shifted_centres(frames, trackpy, ours, ring):
    """Append to ``ours`` and ``ring`` how far each bead's centre (ours; trackpy's ring fit)
    moved from the shift the frame was given, px."""
    for f in frames:
        c0 = np.array([[d.x, d.y] for d in detect_all(f)])
        guess = trackpy.locate(f, 15, minmass=1000)
        r0 = trackpy.locate_brightfield_ring(f, 15, previous_coords=guess)[["x", "y"]].to_numpy()
        for shift in ((0.25, 0.0), (0.0, 0.5), (0.33, -0.41), (0.75, 0.2)):
            g = shifted(f, shift)
            c1 = np.array([[d.x, d.y] for d in detect_all(g)])
            g_tp = trackpy.locate(g, 15, minmass=1000)
            r1 = trackpy.locate_brightfield_ring(g, 15, previous_coords=g_tp)[["x", "y"]]
            for a, b, out in ((c0, c1, ours), (r0, r1.to_numpy(), ring)):
                for q in a:
                    j = np.argmin(np.hypot(*(b - q).T))
                    out.append(np.hypot(*(b[j] - q - shift)))


@needs_real
@pytest.mark.parametrize("share", [0.01, 0.02, 0.05])
def test_salt_and_pepper_noise_neither_hides_a_bead_nor_makes_one(share):
    """1–5 % of the pixels of three real frames at 0 or their depth's top: every bead found,
    and nothing else (before, at 2 %: 10 of 30 beads and 23 false ones; trackpy's locate
    finds all 30), for the 8-bit and the 16-bit version, and for a colour version whose
    three channels have impulses of their own (before: 2 of 30 beads at 2 %, 3 false
    ones). The impulses are removed by a 3×3 median before anything else. A bead's halo centre is fitted to its fringe's extremes,
    which the median moves a little: on ten clean frames, filtered, by 0.06 px in the
    median and 0.17 px at most, and with impulses by 0.07 px in the median and 0.26 px at
    most."""
    _, frames = load_frames(FRAMES, limit=3)
    rng = np.random.default_rng(int(share * 1000))
    shifts = []
    for f in frames:
        clean = detect_all(f)
        colour = np.dstack([with_impulses(f, share, rng) for _ in range(3)])  # per channel
        for noisy in (
            with_impulses(f, share, rng),
            with_impulses(f.astype(np.uint16) * 257, share, rng),
            colour,
        ):
            got = detect_all(noisy)
            assert len(got) == len(clean) == 5
            shifts += [min(np.hypot(d.x - c.x, d.y - c.y) for c in clean) for d in got]
    assert np.median(shifts) < 0.12 and max(shifts) < 0.4


def test_impulses_on_noise_alone_hold_no_particle():
    """Smooth noise with 2 % salt-and-pepper pixels: nothing is a particle."""
    rng = np.random.default_rng(3)
    frame = np.clip(128 + 10 * rng.normal(0, 1, (200, 240)), 0, 255).astype(np.uint8)
    assert detect_all(with_impulses(frame, 0.02, rng)) == []


@needs_real
def test_a_saturated_area_is_not_taken_for_impulse_noise():
    """A real frame whose bright bead cores clip at 255 (0.03 % of its pixels) and a bright
    saturated band: neither is isolated, so the frame is not median-filtered, and its
    detections are those of the frame without the band."""
    _, frames = load_frames(FRAMES, limit=1)
    f = frames[0].copy()
    clean = detect_all(f)
    f[:, 460:] = 255  # 8 % of the frame, away from the beads
    got = detect_all(f)
    assert len(got) == len(clean)
    for d, c in zip(sorted(got, key=lambda d: d.x), sorted(clean, key=lambda d: d.x), strict=True):
        assert np.hypot(d.x - c.x, d.y - c.y) < 1e-9 and abs(d.radius - c.radius) < 1e-9


@settings(max_examples=12, deadline=None)
@given(sigma=st.floats(1.0, 40.0), blur=st.sampled_from([0.0, 1.5, 4.0]), seed=st.integers(0, 9))
def test_noise_and_texture_alone_hold_no_particle(sigma, blur, seed):
    """Frames of white or smoothed Gaussian noise: no particle, at any level."""
    cv2 = pytest.importorskip("cv2")
    noise = np.random.default_rng(seed).normal(0.0, 1.0, (160, 200))
    if blur:
        noise = cv2.GaussianBlur(noise, (0, 0), blur)
        noise /= noise.std()
    frame = np.clip(128.0 + sigma * noise, 0, 255).astype(np.uint8)
    assert detect_all(frame) == []
    assert detect(frame) is None


@pytest.mark.parametrize("amp", [-80.0, 80.0])
def test_a_small_disc_on_a_textured_background_is_judged_against_the_texture(amp):
    """A disc of radius 6 px and contrast 80 on smooth texture of σ 8 (correlated over
    4 px) plus sensor noise of σ 3: ten σ of the background at the disc's scale, found in
    every frame, within 1 px; the texture alone holds no particle."""
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(42)
    h, w, ss = 200, 240, 8
    tex = cv2.GaussianBlur(rng.normal(0.0, 1.0, (h, w)), (0, 0), 4)
    tex /= tex.std()
    yy, xx = np.mgrid[: h * ss, : w * ss]
    for _ in range(6):
        cx, cy = rng.uniform(60, w - 60), rng.uniform(60, h - 60)
        inside = ((xx + 0.5) / ss - 0.5 - cx) ** 2 + ((yy + 0.5) / ss - 0.5 - cy) ** 2 <= 36.0
        disc = cv2.GaussianBlur(inside.reshape(h, ss, w, ss).mean((1, 3)), (0, 0), 1.0)
        noise = rng.normal(0.0, 3.0, (h, w))
        frame = np.clip(128 + 8 * tex + amp * disc + noise, 0, 255).astype(np.uint8)
        got = detect_all(frame)
        assert len(got) == 1
        assert np.hypot(got[0].x - cx, got[0].y - cy) < 1.0
        background = np.clip(128 + 8 * tex + noise, 0, 255).astype(np.uint8)
        assert detect_all(background) == []
