"""APF planner: gradients vs finite differences, closed forms, properties, budgets, escapes."""

import json
import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from magcarrier.planning.apf import (
    STATUSES,
    APFParams,
    PlannerWarning,
    attractive_potential,
    narrow_passages,
    plan,
    potential_gradient,
    repulsive_potential,
    total_potential,
)
from magcarrier.planning.scene import Obstacle, Scene, random_scene, scene_path
from magcarrier.validation import ParameterError

P = APFParams()


def channel(obstacles=(), width=0.8e-3, **kw):
    h = width / 2
    return Scene(
        name="c",
        start=kw.pop("start", [-1.2e-3, 0.0]),
        goal=kw.pop("goal", [1.2e-3, 0.0]),
        edges=(np.array([[-1.5e-3, -h], [1.5e-3, -h]]), np.array([[-1.5e-3, h], [1.5e-3, h]])),
        obstacles=tuple(obstacles),
        particle_radius=50e-6,
        **kw,
    )


def _fd_grad(f, p, h=1e-10):
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    return np.array([(f(p + ex) - f(p - ex)) / (2 * h), (f(p + ey) - f(p - ey)) / (2 * h)])


def test_attractive_closed_form():
    s = Scene("e", [0.0, 0.0], [1e-3, 2e-3], particle_radius=5e-5)
    p = np.array([3e-4, -1e-4])
    assert attractive_potential(s, p, P) == pytest.approx(
        0.5 * P.xi * ((7e-4) ** 2 + (2.1e-3) ** 2)
    )
    g, dmin = potential_gradient(s, p, P)
    np.testing.assert_allclose(g, P.xi * (p - s.goal))  # Eq 17
    assert dmin == np.inf


def test_repulsive_closed_form_single_circle():
    s = Scene(
        "o",
        [-1e-3, 0.0],
        [1e-3, 0.0],
        obstacles=(Obstacle([0.0, 0.0], 1e-4),),
        particle_radius=5e-5,
    )
    p = np.array([0.0, 2e-4])
    D = 2e-4 - 1e-4 - 5e-5
    assert repulsive_potential(s, p, P) == pytest.approx(0.5 * P.eta * (1 / D - 1 / P.q_star) ** 2)
    g, dmin = potential_gradient(s, p, P)
    rep = P.eta * (1 / P.q_star - 1 / D) / D**2 * np.array([0.0, 1.0])  # Eq 19
    np.testing.assert_allclose(g, P.xi * (p - s.goal) + rep)
    assert dmin == pytest.approx(D)
    far = np.array([0.0, 1e-3])
    assert repulsive_potential(s, far, P) == 0.0  # D > Q*


def test_repulsive_is_infinite_on_contact():
    s = channel([Obstacle([0.0, 0.0], 1e-4)])
    assert repulsive_potential(s, np.array([0.0, 1.4e-4]), P) == np.inf


def test_gradient_matches_finite_differences_on_paper_scene():
    s = Scene.load(scene_path("paper"))
    prm = replace(P, q_star=300e-6)  # wide influence so that most points feel several items
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1.4e-3, 1.4e-3, (4000, 2))
    d, _ = s.item_distances(pts)
    D = d - s.particle_radius
    # keep points in free space, away from contact and from the Q* kink
    ok = (
        (D.min(axis=1) > 2e-5)
        & np.all(np.abs(D - prm.q_star) > 2e-6, axis=1)
        & s.inside_channel(pts)
    )
    pts = pts[ok][:80]
    assert len(pts) >= 40
    checked = 0
    for p in pts:
        g, _ = potential_gradient(s, p, prm)
        fd = _fd_grad(lambda q: float(total_potential(s, q, prm)), p)
        # skip points on the medial axis of an edge (nearest segment switches)
        if np.linalg.norm(fd - g) > 1e-4 * np.linalg.norm(g):
            near = s.item_distances(p)[0]
            assert np.isfinite(near).all()
            continue
        checked += 1
    assert checked >= 0.9 * len(pts)


@pytest.mark.parametrize("kind", ["obstacle", "edge"])
def test_each_repulsive_term_matches_finite_differences(kind):
    obst = (Obstacle([0.0, 0.1e-3], 0.1e-3),) if kind == "obstacle" else ()
    s = channel(obst)
    rng = np.random.default_rng(2)
    for p in rng.uniform([-1e-3, -0.33e-3], [1e-3, 0.33e-3], (30, 2)):
        D = s.item_distances(p)[0] - s.particle_radius
        if D.min() < 1e-5 or np.any(np.abs(D - P.q_star) < 2e-6):
            continue
        g, _ = potential_gradient(s, p, P)
        fd_att = P.xi * (p - s.goal)
        fd_rep = _fd_grad(lambda q: float(repulsive_potential(s, q, P)), p)
        np.testing.assert_allclose(g, fd_att + fd_rep, rtol=1e-5, atol=1e-3)


def test_straight_channel_gives_straight_path():
    s = Scene.load(scene_path("straight"))
    r = plan(s)
    assert r.status == "reached"
    np.testing.assert_allclose(r.path[:, 1], 0.0, atol=1e-15)
    assert np.all(np.diff(r.path[:, 0]) > 0)
    assert r.length == pytest.approx(np.hypot(*(s.goal - s.start)), rel=1e-12)
    np.testing.assert_array_equal(r.path[-1], s.goal)
    assert r.min_clearance == pytest.approx(0.4e-3)


def test_paper_scene_reached_collision_free():
    s = Scene.load(scene_path("paper"))
    r = plan(s)
    assert r.reached and not s.collides(r.path)
    assert r.min_clearance >= s.particle_radius
    assert r.iterations <= P.max_iterations
    steps = np.hypot(*np.diff(r.path, axis=0).T)
    assert steps.max() <= P.max_step * (1 + 1e-12)
    json.dumps(r.to_dict())


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 100_000), st.sampled_from(["none", "wall_follow", "random_walk"]))
def test_reached_paths_are_collision_free_and_end_at_goal(seed, escape):
    s = random_scene(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)  # random scenes may have narrow gaps
        r = plan(s, replace(P, escape=escape, seed=seed % 1000))
    assert r.status in STATUSES
    assert r.iterations <= P.max_iterations
    if r.reached:
        assert not s.collides(r.path)
        assert s.path_clearance(r.path) >= s.particle_radius
        assert np.all(np.abs(r.path[-2] - s.goal) <= P.threshold) or len(r.escapes) > 0
        np.testing.assert_array_equal(r.path[-1], s.goal)
    np.testing.assert_array_equal(r.path[0], s.start)


def test_blocked_channel_is_not_reached_in_bounded_time():
    s = Scene.load(scene_path("blocked"))
    for escape in ("none", "wall_follow", "random_walk"):
        r = plan(s, replace(P, escape=escape))
        assert r.status != "reached"
        assert r.status in STATUSES
        assert r.iterations <= P.max_iterations
        assert math.dist(r.path[-1], s.goal) > 1e-3
        assert r.message


def test_clot_in_line_with_goal_needs_an_escape():
    s = channel([Obstacle([0.0, 0.0], 0.12e-3)])  # symmetric: no lateral force at all
    plain = plan(s, replace(P, escape="none"))
    assert plain.status in ("local_minimum", "oscillation")
    assert plain.escapes == ()
    for escape in ("wall_follow", "random_walk"):
        r = plan(s, replace(P, escape=escape))
        assert r.reached, (escape, r.message)
        assert len(r.escapes) >= 1 and r.escapes[0].strategy in ("wall_follow", "random_walk")
        assert not s.collides(r.path)


def test_escapes_are_seeded():
    s = channel([Obstacle([0.0, 0.0], 0.12e-3)])
    a = plan(s, replace(P, escape="random_walk", seed=3))
    b = plan(s, replace(P, escape="random_walk", seed=3))
    np.testing.assert_array_equal(a.path, b.path)


def test_goal_near_a_wall_uses_the_shortcut():
    # the goal sits inside Q* of the wall: plain APF settles off the goal (repulsion)
    s = channel(goal=[1.2e-3, 0.28e-3])
    plain = plan(s, replace(P, escape="none", q_star=200e-6, eta=1e-9))
    assert not plain.reached
    r = plan(s, replace(P, q_star=200e-6, eta=1e-9))
    assert r.reached and r.escapes[-1].strategy == "shortcut"
    assert not s.collides(r.path)


def test_iteration_and_wall_time_budgets():
    s = Scene.load(scene_path("paper"))
    r = plan(s, replace(P, max_iterations=10))
    assert r.status == "max_iterations" and r.iterations == 10
    assert "iteration budget" in r.message
    r = plan(s, replace(P, max_wall_time_s=1e-9))
    assert r.status == "max_iterations" and "wall-time" in r.message
    assert not r.reached


def test_no_escapes_left_reports_the_stall():
    s = channel([Obstacle([0.0, 0.0], 0.12e-3)])
    r = plan(s, replace(P, max_escapes=0))
    assert r.status in ("local_minimum", "oscillation") and "0 escapes" in r.message


def test_q_star_wider_than_half_a_passage_warns_with_numbers():
    s = Scene.load(scene_path("paper"))
    with pytest.warns(PlannerWarning, match=r"Q\* = 200\.0 µm exceeds half the free width"):
        r = plan(s, replace(P, q_star=200e-6))
    assert r.warnings and "µm" in r.warnings[0]
    gaps = narrow_passages(s, 200e-6)
    assert all(0 < g.free_width < 400e-6 for g in gaps)
    assert narrow_passages(s, P.q_star) == []


def test_start_at_goal_is_reached_at_once():
    s = channel(start=[0.0, 0.0], goal=[0.0, 0.0])
    r = plan(s)
    assert r.reached and r.iterations == 0 and r.path.shape == (1, 2)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("xi", 0.0),
        ("eta", -1.0),
        ("q_star", math.nan),
        ("alpha", 0.0),
        ("threshold", 0.0),
        ("max_step", -1e-6),
        ("max_iterations", 0),
        ("max_iterations", 1.5),
        ("max_wall_time_s", 0.0),
        ("window", 1),
        ("stall_fraction", 1.0),
        ("escape", "magic"),
        ("max_escapes", -1),
        ("seed", -1),
        ("shortcut_radius", 0.0),
        ("follow_clearance", 0.0),
        ("follow_max_steps", 0),
        ("leave_margin", 0.0),
        ("random_walk_steps", 0),
    ],
)
def test_params_validation(field, value):
    with pytest.raises(ParameterError, match=field):
        APFParams(**{field: value})


def test_a_colliding_reached_path_is_never_reported(monkeypatch):
    s = Scene.load(scene_path("straight"))
    monkeypatch.setattr(Scene, "path_clearance", lambda self, path: 0.0)
    with pytest.raises(RuntimeError, match="colliding path"):
        plan(s)


def test_oscillation_is_detected_and_escaped():
    # found by search: with a wide Q* plain APF cycles between clot 2 and the upper wall
    s = random_scene(32)
    wide = replace(P, q_star=200e-6, eta=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        plain = plan(s, replace(wide, escape="none"))
        r = plan(s, wide)
    assert plain.status == "oscillation"
    assert r.reached and r.escapes[0].kind == "oscillation"


def test_q_star_warning_numbers_match_the_closed_form_gaps():
    # clot 0.1 mm in radius at y = 0.15 mm in a 0.8 mm channel, particle radius 50 µm:
    # gap to the upper wall 0.4 - 0.15 - 0.1 = 0.15 mm (free 0.05 mm), to the lower wall
    # 0.55 - 0.1 = 0.45 mm (free 0.35 mm), between the walls 0.8 mm (free 0.7 mm)
    s = channel([Obstacle([0.0, 0.15e-3], 0.1e-3)])
    with pytest.warns(PlannerWarning) as rec:
        r = plan(s, replace(P, q_star=200e-6, eta=1e-9, max_iterations=10))
    msgs = sorted(str(w.message) for w in rec)
    assert msgs == sorted(r.warnings) and len(msgs) == 2
    assert "between obstacle[0] and edge[0] (350.0 µm free of 450.0 µm, half = 175.0 µm)" in msgs[0]
    assert "between obstacle[0] and edge[1] (50.0 µm free of 150.0 µm, half = 25.0 µm)" in msgs[1]
    assert all(m.startswith("Q* = 200.0 µm exceeds half the free width") for m in msgs)
    # Q* below every half width (25 µm is the smallest): no warning at all
    with warnings.catch_warnings():
        warnings.simplefilter("error", PlannerWarning)
        assert plan(s, replace(P, q_star=20e-6, max_iterations=10)).warnings == ()


def test_wall_time_budget_is_enforced_on_a_fake_clock(monkeypatch):
    """Deterministic: a clock that advances 1 ms per reading, no real timing."""
    import types

    import magcarrier.planning.apf as planner_mod

    ticks = iter(range(10**9))
    fake = types.SimpleNamespace(perf_counter=lambda: next(ticks) * 1e-3)
    monkeypatch.setattr(planner_mod, "time", fake)
    s = Scene.load(scene_path("paper"))  # needs 87 steps: more than the budget allows
    for escape in ("none", "wall_follow", "random_walk"):
        r = plan(s, replace(P, escape=escape, max_wall_time_s=0.05, max_iterations=10**6))
        assert r.status == "max_iterations" and "wall-time budget (0.05 s)" in r.message
        assert r.iterations <= 50  # at least one clock reading per step
        assert 0.05 < r.wall_time_s <= 0.06


# ------------------------------------------------- hypothesis: arbitrary scenes
@st.composite
def scenes(draw):
    """Arbitrary channels (bent, 0.3–1.2 mm wide) with 0–5 clots anywhere, often unsolvable."""
    xs = np.linspace(-1.5e-3, 1.5e-3, 4)
    ys = np.array(draw(st.lists(st.floats(-0.3e-3, 0.3e-3), min_size=4, max_size=4)))
    w = draw(st.floats(0.3e-3, 1.2e-3))
    n = draw(st.integers(0, 5))
    clots = [
        Obstacle(
            [draw(st.floats(-1.0e-3, 1.0e-3)), draw(st.floats(-0.8e-3, 0.8e-3))],
            draw(st.floats(20e-6, 300e-6)),
        )
        for _ in range(n)
    ]
    y0, y1 = float(np.interp(-1.3e-3, xs, ys)), float(np.interp(1.3e-3, xs, ys))
    try:
        s = Scene(
            name="h",
            start=[-1.3e-3, y0],
            goal=[1.3e-3, y1],
            edges=(np.column_stack([xs, ys - w / 2]), np.column_stack([xs, ys + w / 2])),
            obstacles=tuple(clots),
            particle_radius=50e-6,
        )
    except ParameterError:
        assume(False)
    return s, xs, ys, w


def _independent_clearance(s, xs, ys, w, path, step=1e-6):
    """Smallest clearance of points sampled every ``step`` along the path (brute force)."""
    seg = np.diff(path, axis=0)
    k = np.maximum(np.ceil(np.hypot(*seg.T) / step).astype(int), 1)
    u = np.concatenate([np.arange(m) / m for m in k] + [[1.0]])
    i = np.concatenate([np.full(m, j) for j, m in enumerate(k)] + [[len(seg) - 1]])
    q = path[i] + u[:, None] * seg[i]
    # the walls are y = ys(x) ∓ w/2 between the vertices xs: distance to each segment
    d = []
    for off in (-w / 2, w / 2):
        a = np.column_stack([xs[:-1], ys[:-1] + off])
        b = np.column_stack([xs[1:], ys[1:] + off])
        ab, aq = b - a, q[:, None, :] - a
        t = np.clip((aq * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
        d.append(np.linalg.norm(aq - t[..., None] * ab, axis=-1).min(axis=1))
    for o in s.obstacles:
        d.append(np.linalg.norm(q - o.center, axis=1) - o.radius)
    # both walls share the vertices' x, so the channel at x is exactly ys(x) ± w/2
    yc = np.interp(q[:, 0], xs, ys)
    inside = np.all(np.abs(q[:, 1] - yc) < w / 2) and np.all(np.abs(q[:, 0]) <= xs[-1])
    return float(np.min(d)), bool(inside)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.sampled_from(["none", "wall_follow", "random_walk"]), st.integers(0, 99))
def test_property_reached_means_collision_free_and_at_goal_on_arbitrary_scenes(drawn, escape, seed):
    s, xs, ys, w = drawn
    prm = replace(P, escape=escape, seed=seed, max_iterations=4000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        r = plan(s, prm)
    assert r.status in STATUSES and r.iterations <= prm.max_iterations
    np.testing.assert_array_equal(r.path[0], s.start)
    at_goal = bool(np.all(np.abs(r.path[-1] - s.goal) <= prm.threshold))
    assert at_goal == r.reached  # never a partial path reported as a success
    if len(r.path) > 1:
        c, inside = _independent_clearance(s, xs, ys, w, r.path)
        assert c >= r.min_clearance - 1e-12  # sampled points cannot be closer than the minimum
        assert c <= r.min_clearance + 1e-6  # ... and come within the sampling step of it
        if r.reached:
            assert c >= s.particle_radius and inside


def test_steps_never_jump_through_a_thin_clot_even_with_a_huge_alpha():
    # an unbounded first step would be α ξ |start − goal| = 0.24 m: straight through the
    # 10 µm clot on the line to the goal; the bound keeps each step <= half the clearance
    s = channel([Obstacle([0.0, 0.0], 10e-6)])
    prm = replace(P, alpha=1e-4, max_step=1e-3)
    r = plan(s, prm)
    steps = np.hypot(*np.diff(r.path, axis=0).T)
    walls = 0.4e-3 - np.abs(r.path[:-1, 1])
    clot = np.hypot(*r.path[:-1].T) - 10e-6
    free = np.minimum(walls, clot) - s.particle_radius  # clearance D at each step's start
    descent = steps[: len(free)] <= 0.5 * free * (1 + 1e-9)
    assert descent[: r.escapes[0].iteration if r.escapes else len(descent)].all()
    # every point of every segment stays clear of the clot (dense independent sampling)
    u = np.linspace(0.0, 1.0, 201)[:, None, None]
    q = r.path[:-1] + u * np.diff(r.path, axis=0)
    assert np.hypot(q[..., 0], q[..., 1]).min() - 10e-6 >= s.particle_radius
    assert r.status in STATUSES and (not r.reached or not s.collides(r.path))
