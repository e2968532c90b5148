"""Allocation: only pulling coils, never above i_max, and the inverse of the force law."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from magcarrier.control.allocation import allocate, axis_currents
from magcarrier.control.simulator import default_actuation
from magcarrier.physics.particle import Particle
from magcarrier.validation import ParameterError

P = Particle()
FORCES = arrays(np.float64, (5, 2), elements=st.floats(-1e-5, 1e-5))
POINTS = arrays(np.float64, (5, 2), elements=st.floats(-4e-3, 4e-3))


@given(command=FORCES, xy=POINTS, mode=st.sampled_from(["force", "paper"]))
def test_never_pushing_and_never_above_i_max(command, xy, mode):
    i_max = 2.0
    cmd = command if mode == "force" else command * 1e6  # A in paper mode
    cur = allocate(cmd, xy, default_actuation(), P, mode=mode, i_max=i_max)
    assert cur.shape == (5, 4)
    assert np.all(cur >= 0) and np.all(cur <= i_max)
    # at most one coil per axis; the driven one is on the side of the commanded sign
    assert np.all((cur[:, 0] == 0) | (cur[:, 1] == 0))
    assert np.all((cur[:, 2] == 0) | (cur[:, 3] == 0))
    assert np.all(np.sign(axis_currents(cur)) * np.sign(cmd) >= 0)


def test_single_axis_force_is_reproduced_exactly_by_the_map():
    act = default_actuation()
    xy = np.array([[1e-3, -0.5e-3], [-2e-3, 3e-3]])
    for cmd in (np.array([[3e-9, 0.0], [-1e-9, 0.0]]), np.array([[0.0, -2e-9], [0.0, 5e-10]])):
        cur = allocate(cmd, xy, act, P, mode="force")
        f = act.force(xy, cur, P)
        np.testing.assert_allclose(f[cmd != 0], cmd[cmd != 0], rtol=1e-9)


def test_two_axis_force_includes_the_cross_term():
    act = default_actuation()
    xy = np.array([[0.0, 0.0], [1e-3, 0.5e-3], [-2e-3, -1e-3]])
    cmd = np.array([[1e-9, 1e-9], [-1e-9, 2e-10], [2e-9, -1.5e-9]])
    exact = act.force(xy, allocate(cmd, xy, act, P, mode="force"), P)
    np.testing.assert_allclose(exact, cmd, rtol=1e-6)
    naive = act.force(xy, allocate(cmd, xy, act, P, mode="force", cross_terms=False), P)
    # the paper's per-axis rule ignores the cross term: at the centre it halves a diagonal force
    np.testing.assert_allclose(naive[0], 0.5 * cmd[0], rtol=1e-6)


def test_constant_b_inverse_without_a_map():
    b = 28.0
    cur = allocate(np.array([4e-9, -1e-9]), np.zeros(2), None, P, mode="force", b=b)
    a = P.magnetic_coefficient
    np.testing.assert_allclose(cur, [np.sqrt(4e-9 / (a * b)), 0, 0, np.sqrt(1e-9 / (a * b))])


def test_saturation_and_paper_reading():
    cur = allocate(np.array([[3.0, -0.5], [-0.1, 0.0]]), np.zeros((2, 2)), mode="paper")
    np.testing.assert_array_equal(cur, [[2.0, 0, 0, 0.5], [0, 0.1, 0, 0]])
    big = allocate(np.array([1.0, 1.0]), np.zeros(2), default_actuation(), P, mode="force")
    np.testing.assert_array_equal(big, [2.0, 0, 2.0, 0])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"mode": "push"}, "mode"),
        ({"i_max": 0.0}, "i_max"),
        ({"particle": None, "mode": "force"}, "particle"),
        ({"command": np.zeros(3)}, "command"),
        ({"mode": "force", "b": -1.0}, "b"),
    ],
)
def test_invalid_allocation_inputs(kwargs, name):
    args = {"command": np.zeros(2), "xy": np.zeros(2), "particle": P, "mode": "paper"}
    args.update(kwargs)
    with pytest.raises(ParameterError, match=name):
        allocate(**args)
