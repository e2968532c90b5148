"""The vision experiment's shape: Params validation, quick sizes, a run without real frames."""

import matplotlib
import pytest

from magcarrier.experiments import vision
from magcarrier.reporting.sections import vision as shown
from magcarrier.validation import ParameterError

matplotlib.use("Agg")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_frames": 0}, "n_frames"),
        ({"noise_levels": (1.0, 6.0)}, "noise_levels"),
        ({"duration": 0.0}, "duration"),
        ({"real_limit": -1}, "real_limit"),
        ({"msd_lags": 1}, "msd_lags"),
        ({"check_lags": 1}, "check_lags"),
        ({"config": "default"}, "config"),
    ],
)
def test_params_errors(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        vision.Params(**kwargs)


def test_quick_shrinks_every_size():
    p = vision.Params(quick=True).effective()
    assert p.n_frames <= 20 and p.noise_levels == (vision.MODERATE_NOISE,)
    assert p.duration <= 2.0 and 0 < p.real_limit <= 8
    assert vision.Params().effective() == vision.Params()


@pytest.mark.slow
def test_run_without_real_frames_says_so(tmp_path):
    p = vision.Params(n_frames=3, noise_levels=(3.0,), duration=0.4, frames_dir=str(tmp_path))
    res = vision.run(p)
    assert not res.real.ran
    rows, notes = shown.section(res)
    real_rows = [r for r in rows if r.item == "real frames"]
    assert len(real_rows) == 1 and real_rows[0].ours == "not run"
    assert "not analysed" in notes and str(tmp_path) in notes
    figs = shown.figures(res)
    assert set(figs) == {"fig11_stages", "detection_errors", "track"}
    assert set(vision.tables(res)) == {"detection_errors", "noise_sweep", "track"}


def test_real_frame_figures_draw_from_plain_arrays():
    import numpy as np

    from magcarrier.plotting import vision as pv

    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (60, 80), dtype=np.uint8)
    dets = np.array([[20.0, 30.0, 5.0, 0.9], [50.0, 20.0, 6.0, 0.8]])
    fig = pv.plot_real_detections(frame, dets, dets[:, :2] + 0.2)
    assert len(fig.axes[0].patches) == 2  # one circle per detection
    tracks = np.cumsum(rng.normal(0, 1, (2, 5, 2)), axis=1) + np.array([[[20, 30]], [[50, 20]]])
    fig = pv.plot_real_tracks(tracks, frame)
    assert len(fig.axes[1].lines) == 2
    fig = pv.plot_real_radii(np.array([6.9, 7.0, np.nan, 7.1]), 6.98)
    assert fig.axes[0].get_xlabel() == "radius [px]"
    lags = np.arange(1, 5) / 7
    msds = {"ours": rng.uniform(1, 6, (3, 4)), "trackpy locate": rng.uniform(1, 6, (3, 4))}
    fig = pv.plot_real_msd(lags, msds, {k: (0.01, 2.5) for k in msds}, 2,
                           {"ours": np.array([0.1, -0.05, np.nan]), "trackpy locate": np.zeros(3)},
                           {k: (0.0, -0.1, 0.1) for k in msds})  # fmt: skip
    assert fig.axes[0].get_ylabel() == "MSD [px²]" and len(fig.axes[1].get_xticks()) == 2
    # no detections: the frame alone
    assert len(pv.plot_real_detections(frame, np.zeros((0, 4))).axes[0].patches) == 0


@pytest.mark.slow
def test_quick_run_fits_the_real_frames_msd():
    """Quick sizes still give the static-error rows (8 real frames), ours beside trackpy's."""
    pytest.importorskip("trackpy")
    from magcarrier.vision.real_frames import default_frames_dir

    if not default_frames_dir().is_dir():
        pytest.skip("no shipped frames")
    res = vision.run(vision.Params(quick=True))
    st = res.static
    assert st is not None and st.ours.n_tracks == 5 and st.trackpy.n_tracks == 5
    assert st.sigma2_diff.n == 5 and st.ours.max_lag == vision.REAL_MSD_LAGS
    rows, notes = shown.section(res)
    sigma = [r for r in rows if r.quantity.startswith("static error σ per axis")]
    assert len(sigma) == 2 and {r.unit for r in sigma} == {"px"}
    assert all(r.claim.evidence == "hardware dataset" for r in sigma)
    assert all("real frames (trackpy-examples)" in r.claim.basis for r in sigma)
    assert "locate_brightfield_ring" not in notes and "ring fit" not in notes
    assert "real_msd" in shown.figures(res)
    t = vision.tables(res)["real_static_error"]
    assert t["trackpy_track"].tolist() == res.real.pairs.tolist()
