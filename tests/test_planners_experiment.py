"""Planner and MPC comparison experiments: curvature closed forms, validation, report shape."""

import math

import numpy as np
import pytest

from magcarrier.experiments import mpc_comparison, planner_comparison
from magcarrier.validation import ParameterError


def test_curvature_of_an_arc_is_one_over_its_radius():
    r, angle = 0.5e-3, math.pi / 2
    th = np.linspace(0.0, angle, 400)
    path = np.column_stack([r * np.cos(th), r * np.sin(th)])
    turning, kappa = planner_comparison._curvature(path)
    # chords every 20 µm: the turning misses half a chord angle at each end (1/40 here)
    assert turning == pytest.approx(angle, rel=0.03)
    assert kappa == pytest.approx(1.0 / r, rel=0.02)


def test_curvature_of_a_straight_path_is_zero():
    path = np.column_stack([np.linspace(0, 1e-3, 50), np.zeros(50)])
    assert planner_comparison._curvature(path) == pytest.approx((0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize(
    "kw",
    [
        {"n_scenes": 0},
        {"closed_loop_scenes": 0},
        {"speed": 0.0},
        {"planners": ("apf", "rrt")},
        {"planners": ()},
    ],
)
def test_planner_params_are_validated(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        planner_comparison.Params(**kw)


@pytest.mark.parametrize(
    "kw",
    [
        {"n_seeds": 1},
        {"noise_std": 0.0},
        {"wall_speeds": ()},
        {"wall_speeds": (-1.0,)},
        {"settle_time": 1.0},
    ],
)
def test_mpc_params_are_validated(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        mpc_comparison.Params(**kw)


def test_mpc_verdict_is_computed_from_the_numbers():
    p = mpc_comparison.Params(n_seeds=3)
    sse = {"pid": [4e-6, 5e-6, 6e-6], "anpid": [2e-6, 2.1e-6, 2.2e-6], "mpc": [1e-6, 1e-6, 1.1e-6]}
    metrics = {
        "T": {
            c: {
                "ise_m2s": np.ones(3),
                "sse_m": np.array(v),
                "max_dev_m": np.ones(3),
                "success": np.ones(3, bool),
            }
            for c, v in sse.items()
        }
    }
    res = mpc_comparison.Result(p, ["T"], {"T": "test"}, metrics, {})
    (line,) = mpc_comparison.verdicts(res)
    assert "**mpc**" in line and "intervals separate" in line
    rows, notes = mpc_comparison.section(res)
    assert isinstance(notes, str)
    assert len(rows) == 3 * 4
