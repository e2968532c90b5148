"""The vision experiment's shape: Params validation, quick sizes, a run without real frames."""

import matplotlib
import pytest

from magcarrier.experiments import vision
from magcarrier.validation import ParameterError

matplotlib.use("Agg")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_frames": 0}, "n_frames"),
        ({"noise_levels": (1.0, 6.0)}, "noise_levels"),
        ({"duration": 0.0}, "duration"),
        ({"real_limit": -1}, "real_limit"),
        ({"config": "default"}, "config"),
    ],
)
def test_params_errors(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        vision.Params(**kwargs)


def test_quick_shrinks_every_size():
    p = vision.Params(quick=True).effective()
    assert p.n_frames <= 20 and p.noise_levels == (vision.MODERATE_NOISE,)
    assert p.duration <= 2.0 and 0 < p.real_limit <= 2
    assert vision.Params().effective() == vision.Params()


def test_run_without_real_frames_says_so(tmp_path):
    p = vision.Params(n_frames=3, noise_levels=(3.0,), duration=0.4, frames_dir=str(tmp_path))
    res = vision.run(p)
    assert not res.real.ran
    rows, notes = vision.section(res)
    real_rows = [r for r in rows if r.item == "real frames"]
    assert len(real_rows) == 1 and real_rows[0].ours == "not run"
    assert "not analysed" in notes and str(tmp_path) in notes
    figs = vision.figures(res)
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
    fig = pv.plot_real_radii(np.array([6.9, 7.0, np.nan, 7.1]), 6.98, np.array([8.4, 8.5]))
    assert fig.axes[0].get_xlabel() == "radius [px]"
    # no detections: the frame alone
    assert len(pv.plot_real_detections(frame, np.zeros((0, 4))).axes[0].patches) == 0
