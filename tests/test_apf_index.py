"""The planner's KD-tree item index (``apf._Items``) against the dense sums it replaces.

On scenes with many clots :func:`plan` finds the obstacles near the particle with a
``cKDTree`` instead of evaluating every one. The reference is the dense evaluation
(:func:`potential_gradient`, :meth:`Scene.path_clearance`): values, nearest item and
whole planned paths must agree (the gradient sum to round-off, the rest exactly).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magcarrier.planning import apf
from magcarrier.planning.apf import APFParams, PlannerWarning, plan, potential_gradient
from magcarrier.planning.scene import Obstacle, Scene, random_scene, scene_path

P = APFParams()


def clot_channel(seed: int, n: int = 150, r_max: float = 40e-6) -> Scene:
    """A 3 mm channel (two straight walls, 1.2 mm apart) with ``n`` seeded random clots."""
    rng = np.random.default_rng(seed)
    start, goal = np.array([-1.4e-3, 0.0]), np.array([1.4e-3, 0.0])
    c = np.column_stack([rng.uniform(-1.5e-3, 1.5e-3, n), rng.uniform(-0.6e-3, 0.6e-3, n)])
    r = rng.uniform(3e-6, r_max, n)
    keep = (np.hypot(*(c - start).T) > r + 60e-6) & (np.hypot(*(c - goal).T) > r + 60e-6)
    walls = (
        np.array([[-1.5e-3, -0.6e-3], [1.5e-3, -0.6e-3]]),
        np.array([[-1.5e-3, 0.6e-3], [1.5e-3, 0.6e-3]]),
    )
    obs = tuple(Obstacle(p, q) for p, q in zip(c[keep], r[keep], strict=True))
    return Scene(f"clots-{seed}", start, goal, walls, obs, particle_radius=20e-6)


def _plan(scene: Scene, params: APFParams, tree: bool, monkeypatch) -> apf.PlanResult:
    monkeypatch.setattr(apf, "TREE_MIN_OBSTACLES", 1 if tree else 10**9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        return plan(scene, params)


def test_the_tree_is_used_from_the_threshold_on():
    many = clot_channel(0)
    assert len(many.obstacles) >= apf.TREE_MIN_OBSTACLES
    assert apf._Items(many, P).tree is not None
    paper = random_scene(0)  # 1-5 clots: dense sums, as before
    assert apf._Items(paper, P).tree is None
    assert apf._Items(paper, P, tree=True).tree is not None
    assert apf._Items(Scene("e", (0, 0), (1e-3, 0)), P, tree=True).tree is None  # no obstacle


@pytest.mark.parametrize("seed", range(3))
def test_gradient_dmin_and_nearest_item_match_the_dense_sums(seed):
    scene = clot_channel(seed)
    items = apf._Items(scene, P, tree=True)
    rng = np.random.default_rng(100 + seed)
    pts = np.column_stack([rng.uniform(-1.5e-3, 1.5e-3, 400), rng.uniform(-0.6e-3, 0.6e-3, 400)])
    d_dense = scene.clearance(pts) - scene.particle_radius
    pts = pts[d_dense > 0]  # the planner only visits free points
    n_o = len(scene.obstacles)
    fallbacks = 0
    for p in pts:
        g_ref, dmin_ref = potential_gradient(scene, p, P)
        g, dmin = items.gradient(p)
        np.testing.assert_array_equal(g, g_ref)  # the same bits (sequential sum)
        assert dmin == dmin_ref
        D_ref, G_ref = apf._clearances(scene, p, ends=True)
        D, G, n = items.near(p)
        assert D.min() == D_ref.min()
        np.testing.assert_array_equal(G[np.argmin(D)], G_ref[np.argmin(D_ref)])
        k = len(D) - (len(D_ref) - n_o)  # obstacles in the subset
        assert n == k + len(scene.edges)
        fallbacks += np.all(D[:k] > P.q_star)
    assert fallbacks > 0  # the nearest-surface fallback (nothing repels) was exercised


def test_nearest_item_is_found_far_from_every_clot_with_mixed_radii():
    """The fallback: the nearest surface, not the nearest centre, with very unequal radii."""
    obs = (Obstacle((0.0, 0.0), 400e-6), Obstacle((1.0e-3, 0.0), 5e-6))
    obs += tuple(Obstacle((-3e-3 + 1e-4 * i, 3e-3), 5e-6) for i in range(40))
    scene = Scene("mixed", (-3e-3, -3e-3), (3e-3, -3e-3), obstacles=obs, particle_radius=20e-6)
    items = apf._Items(scene, P, tree=True)
    p = np.array([0.62e-3, 0.0])  # centre 0.38 mm from the small clot, surface 0.22 mm from the big
    D, _, _ = items.near(p)
    assert D.min() == pytest.approx(0.62e-3 - 400e-6 - 20e-6, rel=1e-12)
    assert items.gradient(p)[1] == potential_gradient(scene, p, P)[1]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(2, 60),
    step=st.floats(5e-6, 400e-6),
)
def test_path_clearance_equals_the_dense_check(seed, n, step):
    scene = clot_channel(seed % 7)
    rng = np.random.default_rng(seed)
    path = np.cumsum(rng.normal(0, step, (n, 2)), axis=0) + rng.uniform(-1e-3, 1e-3, 2)
    items = apf._Items(scene, P, tree=True)
    assert items.path_clearance(path) == scene.path_clearance(path)  # negative inside too
    assert items.collides(path) == scene.collides(path)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("escape", ["wall_follow", "random_walk"])
def test_planned_paths_match_the_dense_planner(seed, escape, monkeypatch):
    scene = clot_channel(seed, n=60, r_max=80e-6)
    params = APFParams(escape=escape, seed=seed, max_wall_time_s=60.0)
    dense = _plan(scene, params, False, monkeypatch)
    fast = _plan(scene, params, True, monkeypatch)
    assert (fast.status, fast.iterations, len(fast.escapes)) == (
        dense.status,
        dense.iterations,
        len(dense.escapes),
    )
    np.testing.assert_array_equal(fast.path, dense.path)  # the same bits
    assert fast.min_clearance == dense.min_clearance
    assert [e.strategy for e in fast.escapes] == [e.strategy for e in dense.escapes]


def test_paper_scene_plans_the_same_through_the_tree(monkeypatch):
    scene = Scene.load(scene_path("paper"))
    dense = _plan(scene, P, False, monkeypatch)
    fast = _plan(scene, P, True, monkeypatch)
    assert dense.reached and fast.reached and fast.iterations == dense.iterations
    np.testing.assert_array_equal(fast.path, dense.path)  # the same bits
    assert fast.min_clearance == dense.min_clearance


def test_thousands_of_clots_stay_collision_free(monkeypatch):
    """2,000 clots: the tree plans, the dense final check agrees on its clearance."""
    rng = np.random.default_rng(3)
    obs = tuple(Obstacle(p, 5e-6) for p in rng.uniform(-2e-3, 2e-3, (2000, 2)))
    obs = tuple(o for o in obs if min(np.hypot(*(o.center - (-2.1e-3, -2.1e-3))), 1) > 1e-4)
    scene = Scene("field", (-2.1e-3, -2.1e-3), (2.1e-3, 2.1e-3), obstacles=obs)
    res = _plan(scene, APFParams(max_wall_time_s=60.0), True, monkeypatch)
    assert res.min_clearance == scene.path_clearance(res.path)
    assert res.min_clearance >= scene.particle_radius
    assert res.status in apf.STATUSES
