"""``magcarrier plan``: output, JSON, plot, exit codes and one-line errors."""

import json

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.planning.scene import Scene, scene_path


def test_plan_paper_prints_summary(capsys):
    assert main(["plan", str(scene_path("paper"))]) == 0
    out = capsys.readouterr().out
    assert "status: reached" in out
    assert "points:" in out and "length:" in out and "min clearance:" in out


def test_plan_json(capsys):
    assert main(["plan", str(scene_path("straight")), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "reached"
    path = np.array(d["path"])
    assert path.shape == (d["points"], 2)
    assert d["length_m"] == pytest.approx(2.4e-3)
    assert d["min_clearance_m"] == pytest.approx(0.4e-3)
    s = Scene.load(scene_path("straight"))
    np.testing.assert_allclose(path[0], s.start)
    np.testing.assert_allclose(path[-1], s.goal)


def test_plan_blocked_exits_non_zero(capsys):
    assert main(["plan", str(scene_path("blocked")), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["status"] != "reached"


def test_plan_escape_option(capsys):
    assert main(["plan", str(scene_path("paper")), "--escape", "none", "--seed", "2"]) == 0


def test_plan_plot(tmp_path, capsys):
    out = tmp_path / "fig" / "p.png"
    assert main(["plan", str(scene_path("paper")), "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_file_is_a_one_line_error(tmp_path, capsys):
    assert main(["plan", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and len(err.strip().splitlines()) == 1


def test_bad_scene_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\nstart = [0.0, 0.0]\n')
    assert main(["plan", str(f)]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and "scene.goal" in err
    assert len(err.strip().splitlines()) == 1


def test_warnings_go_to_stderr(tmp_path, capsys):
    s = Scene.load(scene_path("paper"))
    # a narrow gap: shift the free clot toward the upper wall
    from magcarrier.planning.scene import Obstacle

    obst = (*s.obstacles[:2], Obstacle([0.85e-3, 0.6e-3], 0.1e-3))
    f = Scene("narrow", s.start, s.goal, s.edges, obst, s.particle_radius).save(tmp_path / "n.toml")
    main(["plan", str(f)])
    assert "warning: Q* =" in capsys.readouterr().err


def test_plan_a_scene_by_name(capsys):
    assert main(["plan", "straight", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["scene"] == "straight" and d["status"] == "reached"
    assert set(d) >= {"status", "points", "length_m", "min_clearance_m", "path"}
    assert main(["plan", "no_such_scene"]) == 2
    err = capsys.readouterr().err
    assert "'no_such_scene' not found" in err and len(err.strip().splitlines()) == 1


def test_json_is_strict_in_an_open_scene(tmp_path, capsys):
    f = Scene("open", [0.0, 0.0], [1e-3, 0.0], particle_radius=5e-5).save(tmp_path / "o.toml")
    assert main(["plan", str(f), "--json"]) == 0
    text = capsys.readouterr().out
    d = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON: {c}"))
    assert d["min_clearance_m"] is None and d["length_m"] == pytest.approx(1e-3)
