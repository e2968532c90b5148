"""Scenes inside the reservoir, scene files that are not TOML text, plan()'s
argument types, and the near-linear narrow-passage check with capped warnings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.planning.apf import (
    MAX_PASSAGE_WARNINGS,
    APFParams,
    PlannerWarning,
    narrow_passages,
    plan,
)
from magcarrier.planning.scene import Obstacle, Scene, find_scene, scene_path
from magcarrier.validation import ParameterError

STRAIGHT = scene_path("straight").read_text(encoding="utf-8")


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_goal_outside_the_reservoir_is_refused():
    with pytest.raises(ValueError, match=r"goal = .*inside the 10 x 10 mm reservoir") as e:
        Scene("far", start=(0.0, 0.0), goal=(9e-3, 0.0))
    assert "millimetres" not in str(e.value)
    with pytest.raises(ValueError, match=r"obstacle\[0\]\.center"):
        Scene("far", (0, 0), (1e-3, 0), obstacles=(Obstacle((6e-3, 0.0), 1e-4),))
    with pytest.raises(ValueError, match=r"edge\[0\]"):
        Scene("far", (0, 0), (1e-3, 0), edges=(np.array([[-6e-3, 1e-3], [0.0, 1e-3]]),))
    # one particle radius inside the wall is the limit for start and goal
    Scene("edge", start=(0.0, 0.0), goal=(5e-3 - 50e-6, 0.0), particle_radius=50e-6)
    with pytest.raises(ValueError, match="goal"):
        Scene("edge", start=(0.0, 0.0), goal=(5e-3 - 49e-6, 0.0), particle_radius=50e-6)


def test_coordinates_in_millimetres_get_a_hint(tmp_path, capsys):
    f = _write(tmp_path, 'name = "mm"\nstart = [-1.5, 0.0]\ngoal = [1.5, 0.0]\n')
    with pytest.raises(ValueError, match=r"s\.toml: start = .*look like millimetres"):
        Scene.load(f)
    um = _write(tmp_path, 'name = "um"\nstart = [-1500, 0.0]\ngoal = [1500, 0.0]\n', "um.toml")
    with pytest.raises(ValueError, match="look like micrometres"):
        Scene.load(um)
    assert main(["plan", str(f)]) == 2
    err = capsys.readouterr().err
    assert "millimetres" in err and len(err.strip().splitlines()) == 1


def test_bom_binary_and_folder_scene_files(tmp_path, capsys):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + STRAIGHT.encode())
    a, b = Scene.load(bom), Scene.load(scene_path("straight"))
    np.testing.assert_array_equal(a.goal, b.goal)  # a byte-order mark is accepted
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    with pytest.raises(ValueError, match=r"bin\.toml: binary data"):
        Scene.load(binary)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ValueError, match=r"latin\.toml: not UTF-8 text \(byte 11"):
        Scene.load(latin)
    with pytest.raises(FileNotFoundError, match="is a folder"):
        find_scene(tmp_path)
    for argv in (["plan", str(binary)], ["plan", str(tmp_path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert str(tmp_path) in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("arg", "shown"), [("paper", "str 'paper'"), (None, "NoneType None")])
def test_plan_names_a_wrong_scene_argument(arg, shown):
    with pytest.raises(TypeError, match=rf"plan\(scene=\.\.\.\): expected .*Scene, got {shown}"):
        plan(arg)


def test_plan_hints_at_loading_a_scene_name_and_checks_params():
    with pytest.raises(TypeError, match=r"Scene\.load\(find_scene\('paper'\)\)"):
        plan("paper")
    with pytest.raises(TypeError, match=r"plan\(params=\.\.\.\)"):
        plan(Scene.load(scene_path("straight")), {"q_star": 1e-4})


def _brute_force(scene, q_star):
    """All pairs, the O(N²) way: obstacle-obstacle and obstacle-edge free widths."""
    c, r, pr = scene.centers, scene.radii, scene.particle_radius
    out = {}
    for i in range(len(r)):
        for j in range(i + 1, len(r)):
            out[(f"obstacle[{i}]", f"obstacle[{j}]")] = np.hypot(*(c[i] - c[j])) - r[i] - r[j]
        for k, e in enumerate(scene.edges):
            a, b = e[:-1], e[1:]
            t = np.clip(np.einsum("kj,kj->k", c[i] - a, b - a) / np.sum((b - a) ** 2, 1), 0, 1)
            d = np.hypot(*(c[i] - (a + t[:, None] * (b - a))).T).min() - r[i]
            out[(f"obstacle[{i}]", f"edge[{k}]")] = d
    return {k: g for k, g in out.items() if 0 < g - 2 * pr < 2 * q_star}


@pytest.mark.parametrize("seed", range(4))
def test_narrow_passages_match_the_all_pairs_check(seed):
    rng = np.random.default_rng(seed)
    n = 60
    obstacles = tuple(
        Obstacle(p, q)
        for p, q in zip(rng.uniform(-3e-3, 3e-3, (n, 2)), rng.uniform(2e-5, 2e-4, n), strict=True)
    )
    edges = (np.array([[-4.5e-3, 4e-3], [0.0, 4.2e-3], [4.5e-3, 4e-3]]),)
    scene = Scene("rand", (-4.5e-3, -4.5e-3), (4.5e-3, -4.5e-3), edges, obstacles)
    q = APFParams().q_star
    got = {p.between: p.gap for p in narrow_passages(scene, q)}
    want = _brute_force(scene, q)
    assert got.keys() == want.keys() and len(got) > 5
    for k, g in want.items():
        assert got[k] == pytest.approx(g, rel=1e-12, abs=1e-15)
    free = [p.free_width for p in narrow_passages(scene, q)]
    assert free == sorted(free)  # narrowest first


def test_many_clots_give_a_capped_number_of_warnings(capsys, tmp_path):
    rng = np.random.default_rng(1)
    obs = tuple(Obstacle(p, 5e-6) for p in rng.uniform(-4.5e-3, 4.5e-3, (1000, 2)))
    scene = Scene("clots", (-4.9e-3, -4.9e-3), (4.9e-3, 4.9e-3), obstacles=obs)
    n = len(narrow_passages(scene, APFParams().q_star))
    assert n > MAX_PASSAGE_WARNINGS + 1
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = plan(scene, APFParams(max_iterations=50))
    got = [x for x in w if issubclass(x.category, PlannerWarning)]
    assert len(got) == len(res.warnings) == MAX_PASSAGE_WARNINGS + 1
    assert f"and {n - MAX_PASSAGE_WARNINGS} more passages" in res.warnings[-1]
    f = scene.save(tmp_path / "clots.toml")
    main(["plan", str(f)])
    err = capsys.readouterr().err
    assert err.count("warning:") == MAX_PASSAGE_WARNINGS + 1


def test_a_particle_larger_than_the_reservoir_is_named_itself():
    """The radius is refused for what it is, not through the start it pushes out of
    range; a bound's violation by a digit shows the digit."""
    from magcarrier.planning.scene import RESERVOIR_HALF_WIDTH

    with pytest.raises(ParameterError, match=r"particle_radius = 0\.006") as err:
        Scene(
            name="big", start=np.array([0.0, 0.0]), goal=np.array([1e-3, 0.0]), particle_radius=6e-3
        )
    assert err.value.name == "particle_radius"
    with pytest.raises(ParameterError, match=r"-0\.0049500001") as err:
        Scene(name="edge", start=np.array([-RESERVOIR_HALF_WIDTH + 50e-6 - 1e-10, 0.0]),
              goal=np.array([1e-3, 0.0]), particle_radius=50e-6)  # fmt: skip
    assert err.value.name == "start"
