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
