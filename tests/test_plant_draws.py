"""Plant draws (stated priors, reproducible) and the shared paired statistics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.analysis.statistics import failed_runs, paired_difference
from magcarrier.control.plant_draws import PlantPrior, draw_plants
from magcarrier.validation import ParameterError


def test_draws_follow_the_priors():
    prior = PlantPrior(force_error=(-0.2, 0.1), drag_error=(0.0, 0.05), meniscus=(1.0, 4.0),
                       latency_frames=(2, 3))  # fmt: skip
    draws = draw_plants(prior, 400, seed=3)
    f = np.array([d.force_error for d in draws])
    m = np.array([d.meniscus for d in draws])
    assert f.min() >= -0.2 and f.max() <= 0.1 and abs(f.mean() + 0.05) < 0.02
    assert m.min() >= 1.0 and m.max() <= 4.0
    # log-uniform: the median is the geometric mean of the bounds
    assert abs(np.median(m) - 2.0) < 0.25
    assert {d.latency_frames for d in draws} == {2, 3}
    assert [d.index for d in draws] == list(range(400))


def test_a_draw_builds_its_true_system():
    from magcarrier.control.simulator import System

    (d,) = draw_plants(PlantPrior(force_error=(0.21, 0.21), drag_error=(0.1, 0.1)), 1)
    nominal, true = System.build("paper"), d.system()
    # force: a·b scales by (1 + force error); drag by (1 + drag error) (independent closed forms)
    assert true.plant.force_scale / nominal.plant.force_scale == pytest.approx(1.21, rel=1e-12)
    assert true.plant.drag / nominal.plant.drag == pytest.approx(1.1, rel=1e-12)
    assert true.particle.viscosity == pytest.approx(1.1e-3)
    assert d.sampling().latency_frames == d.latency_frames
    assert d.disturbances().meniscus.strength == d.meniscus
    assert d.disturbances(meniscus=False).meniscus is None


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"force_error": (0.3, -0.3)}, "force_error"),
        ({"drag_error": (-1.5, 0.1)}, "drag_error"),
        ({"meniscus": (0.0, 2.0)}, "meniscus"),
        ({"latency_frames": ()}, "latency_frames"),
        ({"latency_frames": (11,)}, "latency_frames"),
        ({"model": "exact"}, "model"),
        ({"fps": 0.0}, "fps"),
    ],
)
def test_bad_priors_are_refused(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        PlantPrior(**kwargs)


@pytest.mark.parametrize(("n", "seed"), [(0, 0), (10_001, 0), (3, -1), (2.5, 0)])
def test_bad_draw_sizes_are_refused(n, seed):
    with pytest.raises(ParameterError):
        draw_plants(PlantPrior(), n, seed)


def test_paired_difference_resolves_a_consistent_shift_and_not_noise():
    rng = np.random.default_rng(1)
    base = rng.lognormal(size=30)
    shifted = paired_difference(base * 0.8, base)  # every draw 20 % lower
    assert shifted.resolved and shifted.sign == -1
    rel = paired_difference(base * 0.8, base, relative=True)
    assert rel.degenerate and not rel.resolved  # exactly −20 % on every draw: zero width
    noise = paired_difference(base + rng.normal(0, 0.5, 30), base + rng.normal(0, 0.5, 30))
    assert noise.lo < noise.hi


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=20))
def test_paired_interval_brackets_the_mean_or_is_degenerate(d):
    d = np.asarray(d)
    res = paired_difference(d, np.zeros_like(d))
    assert res.n == d.size
    if res.degenerate:
        assert res.lo == res.hi == res.mean
    else:
        assert res.lo <= res.mean + 1e-9 * (1 + abs(res.mean)) and res.mean <= res.hi + 1e-9 * (
            1 + abs(res.mean)
        )


def test_paired_difference_refuses_unpaired_arrays():
    with pytest.raises(ParameterError, match="shape of a"):
        paired_difference(np.ones(3), np.ones(4))


def test_failed_counts_stops_non_finite_and_ten_times_the_reference():
    ok = np.array([True, False, True, True, True])
    m = np.array([[1.0, 1.0], [1.0, 1.0], [np.nan, 1.0], [11.0, 1.0], [9.0, 9.0]])
    ref = np.ones((5, 2))
    assert failed_runs(ok, m, ref).tolist() == [False, True, True, True, False]
    with pytest.raises(ParameterError, match="factor"):
        failed_runs(ok, m, ref, factor=1.0)
