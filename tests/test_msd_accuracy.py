"""Static localisation error from the MSD intercept: trackpy's MSD, and simulated Brownian
tracks with a known diffusion coefficient and static error."""

import numpy as np
import pytest

from magcarrier.validation import ParameterError
from magcarrier.vision.accuracy import msd, static_error, static_error_difference

tp_motion = pytest.importorskip("trackpy.motion")


def brownian(n_tracks, n_frames, d_coef, dt, sigma, seed, exposure=0.0, substeps=40):
    """2-D tracks (n_tracks, n_frames, 2): free diffusion seen with static error ``sigma``.

    With an exposure, each frame records the mean position over the first ``exposure`` of
    its interval (motion blur), from a path ``substeps`` times finer than the frames.
    """
    rng = np.random.default_rng(seed)
    if exposure == 0.0:
        steps = rng.normal(0.0, np.sqrt(2 * d_coef * dt), (n_tracks, n_frames, 2))
        steps[:, 0] = 0.0
        x = np.cumsum(steps, axis=1)
    else:
        h = dt / substeps
        fine = np.cumsum(
            rng.normal(0.0, np.sqrt(2 * d_coef * h), (n_tracks, n_frames * substeps, 2)), axis=1
        )
        n_open = round(exposure / h)
        x = fine.reshape(n_tracks, n_frames, substeps, 2)[:, :, :n_open].mean(axis=2)
    return x + rng.normal(0.0, sigma, x.shape)


def as_trajectories(tracks):
    import pandas as pd

    rows = [
        (i, k, x, y)
        for i, t in enumerate(tracks)
        for k, (x, y) in enumerate(t)
        if np.isfinite(x) and np.isfinite(y)
    ]
    return pd.DataFrame(rows, columns=["particle", "frame", "x", "y"])


def test_msd_is_trackpys_imsd_with_gaps():
    tracks = brownian(6, 60, 2.0, 0.1, 0.2, seed=1)
    tracks[2, 10:14] = np.nan  # a gap
    tracks[4, ::7] = np.nan  # scattered misses
    tracks[5, 40:] = np.nan  # a short track
    m, counts = msd(tracks, 8)
    # mpp = 1 and fps = 1: trackpy's units are then px² and frames, as ours
    im = tp_motion.imsd(as_trajectories(tracks), 1.0, 1.0, max_lagtime=8)
    np.testing.assert_allclose(m, im.to_numpy().T, rtol=1e-9, atol=1e-12)
    assert counts[0, 0] == 59 and counts[2, 0] == 59 - 5 and counts[5, 7] == 40 - 8


def test_msd_pooled_over_complete_tracks_is_trackpys_emsd():
    tracks = brownian(5, 25, 2.7, 1 / 7, 0.1, seed=2)
    m, counts = msd(tracks, 6)
    em = tp_motion.emsd(as_trajectories(tracks), 1.0, 1.0, max_lagtime=6)
    pooled = (m * counts).sum(axis=0) / counts.sum(axis=0)
    np.testing.assert_allclose(pooled, em.to_numpy(), rtol=1e-9)


@pytest.mark.parametrize(("d_coef", "sigma"), [(0.5, 0.05), (2.0, 0.2), (5.0, 0.5), (2.0, 0.0)])
def test_recovers_sigma_and_d_within_their_intervals(d_coef, sigma):
    """Fixed seeds, many long tracks: the truth inside both 95 % intervals for most seeds,
    and the estimates unbiased over the seeds."""
    dt, hits_s, hits_d, s2, dd = 0.1, 0, 0, [], []
    for seed in range(20):
        e = static_error(brownian(30, 120, d_coef, dt, sigma, seed), dt)
        m, lo, hi = e.sigma2_interval()
        hits_s += lo <= sigma**2 <= hi
        d, dlo, dhi = e.diffusion_interval()
        hits_d += dlo <= d_coef <= dhi
        s2.append(m)
        dd.append(d)
        assert e.n_tracks == 30 and e.n_points == 30 * 120
    assert hits_s >= 16 and hits_d >= 16, (hits_s, hits_d)
    se = np.std(s2) / np.sqrt(len(s2))
    assert abs(np.mean(s2) - sigma**2) <= 4 * se + 1e-12
    assert abs(np.mean(dd) / d_coef - 1) <= 0.03


def test_the_t_interval_covers_at_the_real_frames_size_a_bootstrap_does_not():
    """Five tracks of 25 frames (the shipped real frames): the Student-t interval over the
    tracks keeps close to its 95 %, a percentile bootstrap over the same five tracks does not."""
    dt, d_coef, sigma, n = 1 / 7, 2.7, 0.1, 300
    rng = np.random.default_rng(7)
    t_hits = boot_hits = 0
    for seed in range(n):
        e = static_error(brownian(5, 25, d_coef, dt, sigma, seed + 1000), dt, max_lag=2)
        _, lo, hi = e.sigma2_interval()
        t_hits += lo <= sigma**2 <= hi
        means = e.sigma2[rng.integers(0, 5, (2000, 5))].mean(axis=1)
        blo, bhi = np.percentile(means, [2.5, 97.5])
        boot_hits += blo <= sigma**2 <= bhi
    assert 0.91 <= t_hits / n <= 0.99, t_hits / n
    assert boot_hits / n <= 0.90, boot_hits / n


def test_motion_blur_correction():
    """An exposure of half the frame interval lowers the intercept by 4D·t_e/3; given the
    exposure, σ² comes back."""
    dt, d_coef, sigma, t_e = 0.1, 2.0, 0.15, 0.05
    tracks = brownian(60, 150, d_coef, dt, sigma, seed=3, exposure=t_e)
    plain = static_error(tracks, dt)
    fixed = static_error(tracks, dt, exposure=t_e)
    _, lo, hi = fixed.sigma2_interval()
    assert lo <= sigma**2 <= hi
    assert plain.sigma2_interval()[2] < sigma**2  # blur alone hides part of the error
    np.testing.assert_allclose(fixed.sigma2 - plain.sigma2, plain.diffusion * t_e / 3)


def test_negative_intercept_gives_an_upper_bound():
    e = static_error(brownian(5, 25, 2.7, 1 / 7, 0.0, seed=11), 1 / 7)
    m, lo, hi = e.sigma2_interval()
    assert lo < 0  # no static error: the interval holds 0
    est, s_lo, s_hi = e.sigma()
    assert not e.resolved and s_lo == 0.0
    # the one-sided 95 % bound sits inside the two-sided interval's upper end
    assert 0 < s_hi**2 < hi and est == np.sqrt(max(m, 0.0))


def test_tracks_too_short_for_the_lags_are_left_out():
    tracks = brownian(4, 30, 1.0, 0.1, 0.1, seed=4)
    tracks[1, 3:] = np.nan  # three points: no pair at lag 3 or 4
    e = static_error(tracks, 0.1, max_lag=4)
    assert e.track_index.tolist() == [0, 2, 3] and e.points.tolist() == [30, 30, 30]
    assert static_error(tracks[:, :3], 0.1, max_lag=4).n_tracks == 0


def test_paired_difference_follows_the_pairs():
    a_tracks = brownian(6, 40, 2.0, 0.1, 0.1, seed=5)
    b_tracks = a_tracks + np.random.default_rng(6).normal(0, 0.2, a_tracks.shape)
    order = np.array([3, 0, 5, 1, 4, 2])  # b's track order[i] is a's particle i
    b_shuffled = np.empty_like(b_tracks)
    b_shuffled[order] = b_tracks
    a, b, b_sh = (static_error(t, 0.1) for t in (a_tracks, b_tracks, b_shuffled))
    d = static_error_difference(a, b)
    d_sh = static_error_difference(a, b_sh, order)
    assert d.n == 6 and d_sh.n == 6
    np.testing.assert_allclose([d.mean, d.lo, d.hi], [d_sh.mean, d_sh.lo, d_sh.hi])
    # b has the larger error on every particle: a − b resolved negative
    assert d.sign == -1
    assert static_error_difference(a, a).degenerate
    dd = static_error_difference(a, b, quantity="diffusion")
    assert dd.n == 6 and np.isfinite(dd.mean)
    no_partner = np.full(6, -1)
    assert static_error_difference(a, b, no_partner).n == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"max_lag": 1}, "max_lag"),
        ({"dt": 0.0}, "dt"),
        ({"exposure": 0.2}, "exposure"),
        ({"exposure": -0.01}, "exposure"),
        ({"confidence": 1.0}, "confidence"),
    ],
)
def test_static_error_rejects(kwargs, name):
    args = {"dt": 0.1, **kwargs}
    with pytest.raises(ParameterError, match=name):
        static_error(np.zeros((2, 10, 2)), **args)


def test_msd_rejects_flat_tracks_and_zero_lag():
    with pytest.raises(ParameterError, match="tracks"):
        msd(np.zeros((10, 2)), 3)
    with pytest.raises(ParameterError, match="max_lag"):
        msd(np.zeros((1, 10, 2)), 0)


def test_difference_rejects_unknown_quantity():
    e = static_error(brownian(3, 20, 1.0, 0.1, 0.1, seed=8), 0.1)
    with pytest.raises(ParameterError, match="quantity"):
        static_error_difference(e, e, quantity="sigma")
