import math

import numpy as np
import pytest

from magcarrier.validation import (
    ParameterError,
    require,
    require_finite,
    require_finite_array,
    require_in_range,
    require_int,
    require_points,
    require_positive,
    require_positive_array,
)


def test_parameter_error_is_value_error_and_names_everything():
    err = ParameterError("radius", -1.0, "> 0")
    assert isinstance(err, ValueError)
    assert "radius" in str(err) and "-1.0" in str(err) and "> 0" in str(err)
    assert (err.name, err.value, err.valid) == ("radius", -1.0, "> 0")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "x", None, True, np.bool_(False)])
def test_require_finite_rejects(bad):
    with pytest.raises(ParameterError, match="finite"):
        require_finite("p", bad)


def test_require_positive():
    assert require_positive("p", 2) == 2.0
    assert require_positive("p", 0, allow_zero=True) == 0.0
    with pytest.raises(ParameterError, match=r"p = 0 .*> 0"):
        require_positive("p", 0)
    with pytest.raises(ParameterError, match=">= 0"):
        require_positive("p", -1e-9, allow_zero=True)


def test_require_in_range_bounds():
    assert require_in_range("p", 1.0, 0, 1) == 1.0
    with pytest.raises(ParameterError, match=r"\[0, 1\)"):
        require_in_range("p", 1.0, 0, 1, hi_open=True)
    with pytest.raises(ParameterError, match=r"\(0, inf\]"):
        require_in_range("p", 0.0, 0, None, lo_open=True)


def test_require_int():
    assert require_int("n", np.int64(3)) == 3
    for bad in (0, 2.0, True, "3"):
        with pytest.raises(ParameterError, match="integer"):
            require_int("n", bad)
    with pytest.raises(ParameterError, match=r"\[1, 5\]"):
        require_int("n", 6, maximum=5)


def test_require_arrays():
    assert require_finite_array("a", [1, 2]).dtype == np.float64
    with pytest.raises(ParameterError, match="finite"):
        require_finite_array("a", [1, np.nan])
    assert require_points("pts", np.zeros((4, 5, 3))).shape == (4, 5, 3)
    with pytest.raises(ParameterError, match=r"\(\.\.\., 3\)"):
        require_points("pts", np.zeros((4, 2)))
    with pytest.raises(ParameterError, match=r"array of shape \(10, 2\)"):
        require_points("pts", np.zeros((10, 2)))


def test_require():
    require(True, "x", 1, "ok")
    with pytest.raises(ParameterError):
        require(False, "x", 1, "ok")


def test_require_positive_array():
    out = require_positive_array("g", [[1, 2], [3, 4]])
    assert out.dtype == np.float64 and out.shape == (2, 2)
    assert np.array_equal(require_positive_array("g", [0.0, 1.0], allow_zero=True), [0.0, 1.0])
    with pytest.raises(ParameterError, match=r"g = .*> 0 \(s\)"):
        require_positive_array("g", [1.0, 0.0], unit="s")
    with pytest.raises(ParameterError, match=">= 0"):
        require_positive_array("g", [-1e-9], allow_zero=True)
    with pytest.raises(ParameterError, match="finite"):
        require_positive_array("g", [1.0, np.inf])


def test_a_bool_in_a_scene_file_names_its_own_field(tmp_path):
    """``radius = true`` is not 1 m: the error names the radius, not the start it would
    then enclose."""
    from magcarrier.planning.scene import Scene

    f = tmp_path / "s.toml"
    f.write_text(
        'name = "s"\nstart = [-1e-3, 0.0]\ngoal = [1e-3, 0.0]\n[[obstacle]]\ncenter = [0.0, 0.0]\nradius = true\n'
    )
    with pytest.raises(
        ValueError,
        match=r"radius = True is out of range: must be a finite real number \(not a bool\)",
    ):
        Scene.load(f)
