"""Scenes: files, validation errors, clearance and segment-wise collision checks."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.physics.particle import Particle
from magcarrier.planning.scene import Obstacle, Scene, find_scene, random_scene, scene_path
from magcarrier.validation import ParameterError

GOOD = """\
name = "t"
start = [-1.0e-3, 0.0]
goal = [1.0e-3, 0.0]
particle_radius = 50e-6
[[edge]]
points = [[-1.5e-3, -0.4e-3], [1.5e-3, -0.4e-3]]
[[edge]]
points = [[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]
[[obstacle]]
center = [0.0, 0.2e-3]
radius = 0.1e-3
"""


def straight(**kw):
    base = dict(
        name="s",
        start=[-1e-3, 0.0],
        goal=[1e-3, 0.0],
        edges=(
            np.array([[-1.5e-3, -0.4e-3], [1.5e-3, -0.4e-3]]),
            np.array([[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]),
        ),
        obstacles=(),
    )
    base.update(kw)
    return Scene(**base)


@pytest.mark.parametrize("name", ["paper", "straight", "blocked"])
def test_shipped_scenes_load_and_round_trip(name, tmp_path):
    s = Scene.load(scene_path(name))
    assert s.name == name
    t = Scene.load(s.save(tmp_path / "x.toml"))
    np.testing.assert_array_equal(t.start, s.start)
    np.testing.assert_array_equal(t.goal, s.goal)
    for a, b in zip(t.edges, s.edges, strict=True):
        np.testing.assert_array_equal(a, b)
    assert [(o.center.tolist(), o.radius) for o in t.obstacles] == [
        (o.center.tolist(), o.radius) for o in s.obstacles
    ]
    assert t.particle_radius == s.particle_radius


def test_paper_scene_layout():
    s = Scene.load(scene_path("paper"))
    assert len(s.edges) == 2 and len(s.obstacles) == 3
    pts = np.concatenate([*s.edges, s.centers, [s.start, s.goal]])
    assert np.all(np.abs(pts) <= 1.5e-3 + 1e-12)  # inside the 3 x 3 mm ROI


def test_default_particle_radius_from_particle_model(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(GOOD.replace("particle_radius = 50e-6\n", ""))
    assert Scene.load(f).particle_radius == Particle().radius


def test_clearance_closed_form():
    s = straight(obstacles=(Obstacle([0.0, 0.0], 0.1e-3),))
    assert s.clearance([0.0, 0.3e-3]) == pytest.approx(0.1e-3)  # 0.2 to obstacle, 0.1 to edge
    assert s.clearance([0.0, 0.05e-3]) == pytest.approx(-0.05e-3)  # inside the obstacle
    assert s.clearance([[-1e-3, 0.0], [-1e-3, 0.35e-3]]) == pytest.approx([0.4e-3, 0.05e-3])
    empty = Scene("e", [0.0, 0.0], [1e-3, 0.0], particle_radius=5e-5)
    assert empty.clearance([0.0, 0.0]) == np.inf


def test_collides_checks_segments_not_vertices():
    s = straight(obstacles=(Obstacle([0.0, 0.0], 0.1e-3),))
    through = np.array([[-0.5e-3, 0.0], [0.5e-3, 0.0]])  # both vertices clear, segment is not
    assert s.clearance(through).min() > s.particle_radius
    assert s.collides(through)
    around = np.array([[-0.5e-3, 0.0], [-0.2e-3, 0.25e-3], [0.2e-3, 0.25e-3], [0.5e-3, 0.0]])
    assert not s.collides(around)
    assert s.collides(around, radius=0.2e-3)
    across_edge = np.array([[-0.5e-3, 0.0], [-0.5e-3, 0.39e-3], [-0.4e-3, 0.6e-3]])
    assert s.collides(across_edge)


def test_leaving_through_the_open_end_collides():
    s = straight()
    out = np.array([[-1e-3, 0.0], [-1.7e-3, 0.0], [-1.7e-3, 0.1e-3]])
    assert s.leaves_channel(out) and s.collides(out)
    assert not s.leaves_channel(np.array([[-1e-3, 0.0], [1e-3, 0.0]]))


def test_item_distances_per_edge_and_gradient():
    s = straight(obstacles=(Obstacle([0.0, 0.0], 0.1e-3),))
    d, g = s.item_distances(np.array([[0.5e-3, 0.1e-3]]))
    np.testing.assert_allclose(d[0], [np.hypot(0.5e-3, 0.1e-3) - 0.1e-3, 0.5e-3, 0.3e-3])
    np.testing.assert_allclose(g[0, 1], [0.0, 1.0])
    np.testing.assert_allclose(g[0, 2], [0.0, -1.0])
    d1, _ = s.item_distances(np.array([0.5e-3, 0.1e-3]))  # single point path agrees
    np.testing.assert_allclose(d1, d[0])
    de, _ = s.item_distances(np.array([0.5e-3, 0.1e-3]), ends=True)
    np.testing.assert_allclose(sorted(de[3:]), [1.0e-3, 2.0e-3])  # to x = +1.5 mm and -1.5 mm


def test_inside_channel():
    s = straight()
    assert s.inside_channel([[0.0, 0.0], [0.0, 0.5e-3], [2e-3, 0.0]]).tolist() == [
        True,
        False,
        False,
    ]


@given(st.integers(0, 10_000))
def test_random_scenes_are_valid_and_seeded(seed):
    a, b = random_scene(seed), random_scene(seed)
    assert 1 <= len(a.obstacles) <= 5
    np.testing.assert_array_equal(a.centers, b.centers)


# ---------------------------------------------------------------- loading errors
def _write(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    ("edit", "entry", "problem"),
    [
        (
            lambda t: t.replace("start = [-1.0e-3, 0.0]", "start = [0.0, 0.2e-3]"),
            "start",
            "particle_radius",
        ),
        (
            lambda t: t.replace("goal = [1.0e-3, 0.0]", "goal = [1.0e-3, 0.37e-3]"),
            "goal",
            "particle_radius",
        ),
        (
            lambda t: t.replace("goal = [1.0e-3, 0.0]", "goal = [1.0e-3, 0.9e-3]"),
            "goal",
            "inside the channel",
        ),
        (
            lambda t: t.replace("start = [-1.0e-3, 0.0]", "start = [-1.0e-3, -0.9e-3]"),
            "start",
            "inside the channel",
        ),
        (lambda t: t.replace("start = [-1.0e-3, 0.0]", "start = [nan, 0.0]"), "start", "finite"),
        (lambda t: t.replace("radius = 0.1e-3", "radius = inf"), "obstacle[0].radius", "finite"),
        (lambda t: t.replace("radius = 0.1e-3", "radius = -0.1e-3"), "obstacle[0].radius", "> 0"),
        (lambda t: t.replace('name = "t"\n', ""), "scene.name", "present"),
        (lambda t: t.replace("goal = [1.0e-3, 0.0]\n", ""), "scene.goal", "present"),
        (lambda t: t.replace("radius = 0.1e-3\n", ""), "obstacle[0].radius", "present"),
        (
            lambda t: t.replace("points = [[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]", "pts = []"),
            "edge[1].points",
            "present",
        ),
        (lambda t: "colour = 1\n" + t, "scene.colour", "one of"),
        (lambda t: t + "colour = 1\n", "obstacle[0].colour", "one of"),
        (
            lambda t: t.replace("start = [-1.0e-3, 0.0]", "start = [1.0, 2.0, 3.0]"),
            "start",
            "shape (..., 2)",
        ),
        (lambda t: t.replace("start = [-1.0e-3, 0.0]", 'start = "here"'), "start", "numbers"),
        (
            lambda t: t.replace(
                "[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]", "[[-1.5e-3, 0.4e-3], [1.5e-3, -0.6e-3]]"
            ),
            "edge[0]/edge[1]",
            "do not cross",
        ),
        (
            lambda t: t.replace(
                "[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]",
                "[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3], [1.5e-3, 0.6e-3], [0.0, 0.3e-3]]",
            ),
            "edge[1]",
            "does not cross itself",
        ),
        (
            lambda t: t.replace(
                "[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]",
                "[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3], [0.0, 0.4e-3]]",
            ),
            "edge[1]",
            "does not cross itself",
        ),
        (
            lambda t: t.replace("[[-1.5e-3, 0.4e-3], [1.5e-3, 0.4e-3]]", "[[-1.5e-3, 0.4e-3]]"),
            "edge[1]",
            "k >= 2",
        ),
        (
            lambda t: t.replace("particle_radius = 50e-6", "particle_radius = 0.0"),
            "particle_radius",
            "in (0, 0.005)",
        ),
    ],
)
def test_loading_errors_name_file_entry_and_problem(tmp_path, edit, entry, problem):
    f = _write(tmp_path, edit(GOOD))
    with pytest.raises(ValueError) as exc:
        Scene.load(f)
    msg = str(exc.value)
    assert str(f) in msg
    assert entry in msg
    assert problem in msg


def test_good_fixture_loads(tmp_path):
    s = Scene.load(_write(tmp_path, GOOD))
    assert s.name == "t" and len(s.obstacles) == 1


def test_invalid_toml(tmp_path):
    with pytest.raises(ValueError, match="invalid TOML"):
        Scene.load(_write(tmp_path, "name = \n"))


def test_missing_file(tmp_path):
    with pytest.raises(OSError):
        Scene.load(tmp_path / "none.toml")


def test_errors_in_code():
    with pytest.raises(ParameterError, match="name"):
        straight(name="")
    with pytest.raises(ParameterError, match="obstacle\\[0\\]"):
        straight(obstacles=("clot",))
    with pytest.raises(ParameterError, match="center"):
        Obstacle([0.0, 0.0, 0.0], 1e-4)
    with pytest.raises(ParameterError, match="repeated"):
        straight(edges=(np.array([[0.0, 0.0], [0.0, 0.0], [1e-3, 0.0]]),))


@pytest.mark.parametrize(
    ("text", "entry", "problem"),
    [
        ("edge = 5\n", "edge", "array of tables"),
        ("obstacle = 5\n", "obstacle", "array of tables"),
        ("edge = [1, 2]\n", "edge[0]", "a table"),
    ],
)
def test_malformed_tables(tmp_path, text, entry, problem):
    head = 'name = "t"\nstart = [0.0, 0.0]\ngoal = [1e-3, 0.0]\n'
    with pytest.raises(ValueError) as exc:
        Scene.load(_write(tmp_path, head + text))
    assert entry in str(exc.value) and problem in str(exc.value)


def test_collides_radius_and_random_scene_errors():
    s = straight()
    with pytest.raises(ParameterError, match="radius"):
        s.collides(np.zeros((2, 2)), radius=-1.0)
    with pytest.raises(ParameterError, match="min_gap"):
        random_scene(0, min_gap=50e-6)
    with pytest.raises(ParameterError, match="n_obstacles"):
        random_scene(0, n_obstacles=6)


def test_path_clearance_single_point_and_empty_scene():
    s = straight()
    assert s.path_clearance(np.array([[0.0, 0.1e-3]])) == pytest.approx(0.3e-3)
    empty = Scene("e", [0.0, 0.0], [1e-3, 0.0], particle_radius=5e-5)
    assert empty.path_clearance(np.array([[0.0, 0.0], [1e-3, 0.0]])) == np.inf
    assert not empty.leaves_channel(np.array([[0.0, 0.0], [1e-3, 0.0]]))
    assert empty.channel_polygon() is None and empty.inside_channel([0.0, 5.0])


# ---------------------------------------------------------------- finding scenes
def test_start_or_goal_in_an_obstacle_names_the_item(tmp_path):
    f = _write(tmp_path, GOOD.replace("start = [-1.0e-3, 0.0]", "start = [0.0, 0.2e-3]"))
    with pytest.raises(ValueError, match=r"start = .*inside obstacle\[0\]: clearance -0\.0001 m"):
        Scene.load(f)
    f = _write(tmp_path, GOOD.replace("goal = [1.0e-3, 0.0]", "goal = [1.0e-3, 0.37e-3]"))
    with pytest.raises(ValueError, match=r"goal = .*too close to edge\[1\]: clearance 3e-05 m"):
        Scene.load(f)


def test_scene_path_searches_the_environment_folders_first(tmp_path, monkeypatch):
    from magcarrier.planning import scene as scene_mod

    own = tmp_path / "mine"
    own.mkdir()
    Scene.load(scene_path("straight")).save(own / "paper.toml")  # shadows the shipped one
    (own / "extra.toml").write_text(GOOD)
    monkeypatch.setenv(scene_mod.SCENES_ENV, f"{tmp_path / 'missing'}{scene_mod.os.pathsep}{own}")
    assert scene_path("paper") == own / "paper.toml"
    assert Scene.load(scene_path("extra")).name == "t"
    assert scene_path("blocked") == scene_mod.SCENES_DIR / "blocked.toml"
    # an installed package without the source tree: only the environment folders
    monkeypatch.setattr(scene_mod, "SCENES_DIR", tmp_path / "site-packages" / "data" / "scenes")
    assert scene_path("extra") == own / "extra.toml"
    with pytest.raises(FileNotFoundError, match=r"'blocked' not found in .*MAGCARRIER_SCENES"):
        scene_path("blocked")


def test_find_scene_takes_a_file_or_a_name(tmp_path):
    assert find_scene("paper") == scene_path("paper")
    f = Scene.load(scene_path("straight")).save(tmp_path / "mine.toml")
    assert find_scene(f) == f and find_scene(str(f)) == f
    with pytest.raises(FileNotFoundError, match="scene file not found"):
        find_scene(tmp_path / "none.toml")
    with pytest.raises(FileNotFoundError, match="scene file not found"):
        find_scene("paper.toml")  # a suffix makes it a path, not a name
    with pytest.raises(FileNotFoundError, match="'no_such_scene' not found"):
        find_scene("no_such_scene")
