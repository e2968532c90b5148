"""Fast-marching and grid-search planners: closed forms, exact checks, failures, validation."""

import math
import warnings

import numpy as np
import pytest

from magcarrier.planning import fmm, grid_search
from magcarrier.planning.planners import PLANNERS, plan
from magcarrier.planning.scene import Obstacle, Scene, random_scene, scene_path
from magcarrier.validation import ParameterError

R_P = 50e-6


def open_scene(obstacles=(), start=(-1.2e-3, 0.0), goal=(1.2e-3, 0.0)):
    """No walls: a box around start/goal (and one far clot so the grid spans ±0.8 mm)."""
    far = (Obstacle(np.array([0.0, 2.0e-3]), 0.1e-3), Obstacle(np.array([0.0, -2.0e-3]), 0.1e-3))
    return Scene(
        name="open",
        start=np.array(start),
        goal=np.array(goal),
        obstacles=tuple(obstacles) + far,
        particle_radius=R_P,
    )


def around_circle(d: float, radius: float) -> float:
    """Shortest path between two points at distance d on opposite sides of a circle
    of radius R (tangent, arc, tangent)."""
    t = math.sqrt(d * d - radius * radius)
    arc = radius * (math.pi - 2.0 * math.acos(radius / d))
    return 2.0 * t + arc


@pytest.mark.parametrize("name", ["fmm", "grid"])
def test_straight_channel_is_the_straight_segment(name):
    sc = Scene.load(scene_path("straight"))
    res = plan(sc, name)
    assert res.status == "reached"
    assert res.length == pytest.approx(2.4e-3, rel=2e-3)
    np.testing.assert_allclose(res.path[0], sc.start)
    np.testing.assert_allclose(res.path[-1], sc.goal)


def test_grid_shortest_path_around_a_clot_matches_the_tangent_arc_closed_form():
    r_obs = 0.3e-3
    margin = 10e-6
    sc = open_scene([Obstacle(np.array([0.0, 0.0]), r_obs)])
    res = grid_search.plan(sc, grid_search.GridParams(clearance_weight=0.0, margin=margin))
    assert res.status == "reached"
    reach = r_obs + R_P + margin  # the path keeps this from the centre
    lower = around_circle(1.2e-3, r_obs + R_P)  # the true shortest path at zero margin
    upper = around_circle(1.2e-3, reach)
    # string pulling over grid vertices stays within 3 % of the taut path (measured 2.6 %)
    assert lower <= res.length <= upper * 1.03, (res.length, lower, upper)
    assert res.min_clearance >= R_P


def test_clearance_weight_buys_clearance_with_length():
    sc = Scene.load(scene_path("paper"))
    short = grid_search.plan(sc, grid_search.GridParams(clearance_weight=0.0))
    safe = grid_search.plan(sc, grid_search.GridParams(clearance_weight=4.0))
    assert short.status == safe.status == "reached"
    assert safe.min_clearance > short.min_clearance
    assert safe.length >= short.length


def test_clearance_field_equals_the_scenes_exact_clearance():
    sc = Scene.load(scene_path("paper"))
    g = grid_search.occupancy_grid(sc, 20e-6, 10e-6, 50e-6, 100_000)
    xx, yy = np.meshgrid(g.x, g.y)
    np.testing.assert_allclose(g.clearance, sc.clearance(np.stack([xx, yy], -1)), atol=1e-15)
    assert np.all(g.clearance[g.free] >= R_P + 10e-6)


def test_occupancy_grid_respects_max_cells():
    sc = Scene.load(scene_path("paper"))
    g = grid_search.occupancy_grid(sc, 1e-6, 0.0, 0.0, 10_000)
    assert g.free.size <= 10_000 * 1.1
    assert g.cell > 1e-6


def test_fmm_arrival_time_in_free_space_is_the_distance():
    sc = open_scene()
    grid, t = fmm.arrival_time(sc)
    i, j = grid.index(sc.start)
    d = float(np.hypot(*(grid.point(i, j) - sc.goal)))
    # saturated speed 1: T = distance to the zero level (one cell around the goal)
    assert t[i, j] == pytest.approx(d - grid.cell, rel=5e-3)


@pytest.mark.parametrize("name", ["fmm", "grid"])
def test_blocked_scene_has_no_path(name):
    res = plan(Scene.load(scene_path("blocked")), name)
    assert res.status == "no_path"
    assert not res.reached
    assert res.path.shape == (1, 2)


@pytest.mark.parametrize("name", ["fmm", "grid"])
@pytest.mark.parametrize("seed", range(8))
def test_random_scenes_are_solved_without_collision(name, seed):
    sc = random_scene(seed)
    res = plan(sc, name)
    assert res.status == "reached", res.message
    assert not sc.collides(res.path)
    assert res.min_clearance == pytest.approx(sc.path_clearance(res.path))


def test_fmm_keeps_more_clearance_than_the_shortest_path():
    sc = Scene.load(scene_path("paper"))
    f = fmm.plan(sc)
    s = grid_search.plan(sc, grid_search.GridParams(clearance_weight=0.0))
    assert f.min_clearance > s.min_clearance + 20e-6
    assert f.length >= s.length


def test_fmm_reports_a_descent_that_runs_out_of_steps():
    sc = Scene.load(scene_path("straight"))
    res = fmm.plan(sc, fmm.FMMParams(max_steps=10))
    assert res.status == "no_path"
    assert "did not reach" in res.message


def test_planners_dispatch():
    sc = Scene.load(scene_path("straight"))
    assert PLANNERS == ("apf", "fmm", "grid")
    for name in PLANNERS:
        assert plan(sc, name, quiet=True).reached
    with pytest.raises(ParameterError, match="planner"):
        plan(sc, "rrt")


@pytest.mark.parametrize(
    ("cls", "kw"),
    [
        (grid_search.GridParams, {"cell": 0.0}),
        (grid_search.GridParams, {"margin": -1e-6}),
        (grid_search.GridParams, {"clearance_weight": -1.0}),
        (grid_search.GridParams, {"clearance_scale": 0.0}),
        (grid_search.GridParams, {"pad": float("nan")}),
        (grid_search.GridParams, {"max_cells": 10}),
        (fmm.FMMParams, {"cell": -1.0}),
        (fmm.FMMParams, {"margin": -1.0}),
        (fmm.FMMParams, {"clearance_scale": 0.0}),
        (fmm.FMMParams, {"min_speed": 0.0}),
        (fmm.FMMParams, {"min_speed": 1.5}),
        (fmm.FMMParams, {"step": 0.0}),
        (fmm.FMMParams, {"keep_every": 0}),
        (fmm.FMMParams, {"max_steps": 5}),
        (fmm.FMMParams, {"pad": -1.0}),
        (fmm.FMMParams, {"max_cells": 1}),
    ],
)
def test_invalid_parameters_name_the_parameter(cls, kw):
    (name,) = kw
    with pytest.raises(ParameterError, match=name):
        cls(**kw)


@pytest.mark.parametrize("name", ["fmm", "grid"])
def test_cli_plan_planner_flag(name, capsys):
    import json

    from magcarrier.cli import main

    assert main(["plan", "straight", "--planner", name, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "reached"
    assert out["length_m"] == pytest.approx(2.4e-3, rel=2e-3)
    assert main(["plan", "blocked", "--planner", name]) == 1


def _scene(start, goal, clots):
    return Scene(name="probe", start=np.array(start), goal=np.array(goal),
                 obstacles=tuple(Obstacle(np.array(c), r) for c, r in clots),
                 particle_radius=R_P)  # fmt: skip


@pytest.mark.parametrize("name", PLANNERS)
def test_the_way_round_the_outermost_clot_is_on_the_grid(name):
    """One clot on the start-goal line, nothing else: the grid spans the particle and its
    margin beyond the clot (a bounding box plus pad alone does not), so every planner goes
    round it, no shorter than the tangent-arc closed form."""
    scene = _scene((-1.0e-3, 0.0), (1.0e-3, 0.0), [((0.0, 0.0), 0.3e-3)])
    res = plan(scene, name)
    assert res.reached, res.message
    assert not scene.collides(res.path)
    assert res.length >= around_circle(1.0e-3, 0.3e-3 + R_P) - 1e-9


@pytest.mark.parametrize("name", PLANNERS)
def test_no_planner_reaches_the_goal_by_leaving_the_reservoir(name):
    """A clot reaching through the +x wall: the short way round it is outside the reservoir.
    The grid planners take the long way inside; the potential field, which has no term for
    the walls, says it left the reservoir instead of reached."""
    scene = _scene((4.9e-3, -1.5e-3), (4.9e-3, 1.5e-3), [((4.6e-3, 0.0), 0.6e-3)])
    res = plan(scene, name)
    inside = scene.inside_reservoir(res.path)
    if name == "apf":
        assert res.status == "left_reservoir" and not inside.all()
        assert "leaves the reservoir" in res.message
    else:
        assert res.reached and inside.all() and not scene.collides(res.path)
        assert res.path[:, 0].min() < 4.6e-3 - 0.6e-3 - R_P  # round the inner side


def test_fmm_descent_leaves_a_ridge_of_the_arrival_time():
    """Start, clot and goal on one diagonal from corner to corner: the start is on the ridge
    of T behind the clot, where central differences lead into the clot; the descent steps
    off it and arrives, as the grid search does, within 5 % of the grid path's length."""
    lim = 5e-3 - R_P
    scene = _scene((-lim, -lim), (lim, lim), [((0.0, 0.0), 0.5e-3)])
    f, g = fmm.plan(scene), grid_search.plan(scene)
    assert f.reached and g.reached, (f.message, g.message)
    assert not scene.collides(f.path) and scene.inside_reservoir(f.path).all()
    assert abs(f.length - g.length) < 0.05 * g.length


def test_inside_reservoir_is_the_particles_centre_square():
    scene = _scene((0.0, 0.0), (1e-3, 0.0), [])
    lim = 5e-3 - R_P
    pts = np.array([[lim, -lim], [lim + 1e-9, 0.0], [0.0, -lim - 1e-9], [0.0, 0.0]])
    np.testing.assert_array_equal(scene.inside_reservoir(pts), [True, False, False, True])
    assert scene.inside_reservoir(pts.reshape(2, 2, 2)).shape == (2, 2)


@pytest.mark.parametrize("name", ["fmm", "grid"])
def test_a_start_and_goal_nearer_a_wall_than_the_margin_leave_it_along_a_clear_segment(name):
    """The straight channel with start and goal 55 µm from its walls (the particle's radius
    is 50 µm, the planners' margin 10 µm more): their own cells are not free, so the path
    enters and leaves the grid by the nearest free cell a clear segment reaches."""
    base = Scene.load(scene_path("straight"))
    scene = Scene(name="near", start=np.array([-1.2e-3, -0.345e-3]), goal=np.array([1.2e-3, 0.345e-3]),
                  edges=base.edges, particle_radius=R_P)  # fmt: skip
    res = plan(scene, name)
    assert res.reached, res.message
    np.testing.assert_array_equal(res.path[0], scene.start)
    np.testing.assert_array_equal(res.path[-1], scene.goal)
    assert not scene.collides(res.path)
    assert res.min_clearance == pytest.approx(0.055e-3, abs=1e-9)  # at the start and goal
    assert res.length < 1.05 * np.hypot(2.4e-3, 0.69e-3)


def test_entry_cell_is_none_when_no_clear_segment_reaches_a_usable_cell():
    scene = _scene((-1.0e-3, 0.0), (1.0e-3, 0.0), [((0.0, 0.0), 0.3e-3)])
    grid = grid_search.occupancy_grid(scene, 10e-6, 10e-6, 50e-6, 400_000)
    own = grid_search.entry_cell(grid, scene, scene.start, grid.free, 10e-6)
    assert own == grid.index(scene.start)
    none = np.zeros_like(grid.free)
    assert grid_search.entry_cell(grid, scene, scene.start, none, 10e-6) is None


def test_a_scene_of_more_than_two_edges_warns_that_it_has_no_channel():
    """Two walls and a third edge across the channel: with three edges there is no channel
    polygon to stay in, and every planner is told so (the path may go round outside)."""
    from magcarrier.planning.apf import PlannerWarning

    base = Scene.load(scene_path("straight"))
    across = np.array([[0.0, -0.3e-3], [0.0, 0.3e-3]])
    scene = Scene(name="three", start=base.start, goal=base.goal, edges=(*base.edges, across))
    assert scene.channel_polygon() is None and scene.inside_channel(scene.goal)
    for name in PLANNERS:
        with pytest.warns(PlannerWarning) as seen:  # the APF also warns of the narrow gaps
            plan(scene, name)
        said = [str(w.message) for w in seen]
        assert any("'three' has 3 edges: only two edges make a channel" in m for m in said)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan(base, "grid")  # two edges: a channel, no warning
        plan(scene, "grid", quiet=True)
