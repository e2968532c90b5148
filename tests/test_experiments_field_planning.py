"""Experiments of Figs 3, 4, 4b and 6 (``magcarrier.experiments``): the shape
(Params → run → Result, tables; the section's rows and figures), rows carry the paper's values,
numbers in the notes follow the inputs, bad input is rejected."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.figure import Figure

from magcarrier import paper
from magcarrier.artifacts import save_tables
from magcarrier.experiments import coil_field, curve_fit, force_maps, planning
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import FitRange, axial_db2_dx
from magcarrier.physics.particle import Particle
from magcarrier.planning.scene import scene_path
from magcarrier.reporting.publish import publish
from magcarrier.reporting.sections import coil_field as coil_section
from magcarrier.reporting.sections import curve_fit as fit_section
from magcarrier.reporting.sections import force_maps as maps_section
from magcarrier.reporting.sections import planning as plan_section
from magcarrier.validation import ParameterError
from tests._report_helpers import by_quantity, check_tables

# --- coil_field (Fig 3) -------------------------------------------------------------


@pytest.fixture(scope="module")
def coil_res():
    return coil_field.run(coil_field.Params(current=0.8, n_axis=41, n_grid=7))


def test_coil_field_rows_follow_eq8_and_scale_with_current_squared(coil_res):
    rows, notes = coil_section.section(coil_res)
    q = by_quantity(rows)
    coil = Coil()
    b15 = float(coil.axial_field(np.array([paper.B_DISTANCE]), 0.8)[0])
    # exact loop sum on the axis = Eq 8 (independent implementation, closed-form loop sum)
    assert q["B at 15 mm, 0.8 A"].ours == pytest.approx(b15 * 1e3, rel=1e-9)
    assert q["B at 15 mm, 0.8 A"].unit == "mT"
    # ∂(B²)/∂x = 2 B ∂B/∂x, and B² ∝ I²: 0.64 × the 1 A value of the Eq 9 profile
    g = q["∂(B²)/∂x at 15 mm, 0.8 A"].ours
    assert g == pytest.approx(
        2 * q["B at 15 mm, 0.8 A"].ours * 1e-3 * q["∂B/∂x at 15 mm, 0.8 A"].ours
    )
    assert abs(g) == pytest.approx(
        0.64 * float(axial_db2_dx(coil, np.array([paper.B_DISTANCE]))[0]), rel=1e-6
    )
    assert q["∂B/∂x at 15 mm, 0.8 A"].ours < 0
    assert coil_res.axis_dev < 1e-9
    assert "μr = 100" in notes and "1,400 loops" in notes


def test_coil_field_notes_follow_the_coil():
    """A different winding changes the numbers the text quotes (nothing is hard-coded)."""
    coil = Coil(turns=700, winding_length=35e-3, core_factor=50.0)
    res = coil_field.run(coil_field.Params(coil=coil, current=1.2, n_axis=11, n_grid=5))
    rows, notes = coil_section.section(res)
    assert "μr = 50" in notes and "700 loops" in notes and f"i = 1…{coil.n_axial}" in notes
    assert "B at 15 mm, 1.2 A" in by_quantity(rows)
    assert "1.44 × the 1 A value" in by_quantity(rows)["∂(B²)/∂x at 15 mm, 1.2 A"].note


def test_coil_field_table_units_and_figure(coil_res, tmp_path):
    t = coil_field.tables(coil_res)["fig03_axial_field"]
    np.testing.assert_allclose(t["x_mm"][-1], 50.0)
    np.testing.assert_allclose(
        t["dB2_dx_T2_per_m"], 2 * t["B_exact_mT"] * 1e-3 * t["dB_dx_T_per_m"]
    )
    paths = save_tables(tmp_path, coil_field.tables(coil_res))
    assert [p.name for p in paths] == ["fig03_axial_field.csv"]
    assert paths[0].read_text().splitlines()[0].startswith("x_mm")
    figs = coil_section.figures(coil_res)
    assert list(figs) == ["fig03_axial_field"] and isinstance(figs["fig03_axial_field"], Figure)


@pytest.mark.parametrize(("kw", "name"), [({"current": 0.0}, "current"), ({"n_axis": 1}, "n_axis"),
                                          ({"z_max": -1.0}, "z_max"), ({"n_grid": 1}, "n_grid"),
                                          ({"reservoir_half": 0.0}, "reservoir_half")])  # fmt: skip
def test_coil_field_rejects_bad_input(kw, name):
    with pytest.raises(ParameterError, match=name):
        coil_field.Params(**kw)


def test_publish_writes_figures_tables_and_section(coil_res, tmp_path):
    out = publish(coil_field, coil_res, tmp_path / "fig03", "fig03", "Fig 3")
    assert [p.name for p in out["figures"]] == ["fig03_axial_field.png"]
    assert out["section"].name == "report.json" and out["section"].is_file()
    assert all(p.is_file() for p in out["tables"])


# --- curve_fit (Fig 4 / Eq 9) -------------------------------------------------------


@pytest.fixture(scope="module")
def fit_res():
    return curve_fit.run(curve_fit.Params(fit_range=FitRange(0.0, 30e-3, 31)))


def test_curve_fit_rows_carry_the_papers_coefficients_and_b(fit_res):
    fit = fit_res.fit
    rows, notes = fit_section.section(fit_res)
    coeff = [r for r in rows if r.quantity.startswith("coefficient")]
    assert [r.paper for r in coeff] == [float(c) for c in paper.EQ9_COEFFS_PAPER]
    np.testing.assert_allclose([r.ours for r in coeff], fit.coeffs_paper_units)
    # the paper's Eq 9 is ≈ 1.2× ours (the note says so): ratio of the leading terms
    assert 1 / 1.35 < coeff[0].ratio < 1 / 1.1
    q = by_quantity(rows)
    assert q["b at 15 mm"].paper == paper.b_constant("paper")
    assert q["b at 15 mm"].ours == paper.b_constant("si")
    assert "0–30 mm" in q["R² of the cubic"].note and "31 samples" in q["R² of the cubic"].note
    assert "mT²/mm" in notes and "28 T²/m" in notes
    t = curve_fit.tables(fit_res)
    check_tables(t)
    np.testing.assert_allclose(t["fig04_samples"]["residual_T2_per_m"], t["fig04_samples"]["dB2_dx_T2_per_m"] - t["fig04_samples"]["fit_T2_per_m"], atol=1e-9)  # fmt: skip
    assert list(fit_section.figures(fit_res)) == ["fig04_curve_fit"]


def test_curve_fit_b_is_the_mean_of_eq9_over_10_to_20_mm(fit_res):
    """Closed form: the mean of a cubic over [a, b] is the difference of its antiderivative."""
    c = np.polyint(paper.EQ9_COEFFS_PAPER)
    mean = (np.polyval(c, 20.0) - np.polyval(c, 10.0)) / 10.0 * paper.EQ9_UNIT_SI
    assert fit_res.eq9_mean == pytest.approx(mean, rel=1e-6)
    row = by_quantity(fit_section.section(fit_res)[0])["b vs the mean of Eq 9 over 10–20 mm"]
    assert row.ours == pytest.approx(27.32, abs=0.01) and row.paper == 28.0
    # the root of Eq 9 closes the fitted range
    assert np.polyval(paper.EQ9_COEFFS_PAPER, fit_res.eq9_root * 1e3) == pytest.approx(0, abs=1e-6)


def test_curve_fit_rejects_bad_range():
    with pytest.raises(ParameterError, match="b_mean_range"):
        curve_fit.Params(b_mean_range=(20e-3, 10e-3))


# --- force_maps ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def maps_res():
    return force_maps.run(force_maps.Params(n=9, n_core=5))


def test_force_maps_core_rows_obey_stokes_and_the_square_of_the_current(maps_res):
    particle = Particle()
    by = {(r.core, r.current): r for r in maps_res.core_rows}
    for core in ("μr = 100 (paper)", "demagnetisation estimate"):
        one, two = by[(core, 1.0)], by[(core, 2.0)]
        assert two.force == pytest.approx(4 * one.force)  # F ∝ I²
        assert one.speed == pytest.approx(float(particle.terminal_velocity(one.force)))
    rows, notes = maps_section.section(maps_res)
    speed_rows = [r for r in rows if r.quantity.startswith("terminal speed")]
    assert {r.paper for r in speed_rows} == {paper.SPEED_BOUND * 1e3}
    assert all(r.unit == "mm/s" for r in speed_rows)
    assert by_quantity(rows)["core factor B/B_air at 15 mm"].paper == 100.0
    assert "μr = 100" in notes
    # the notes quote the computed demagnetising factor and speeds
    assert f"N = {maps_res.core.demagnetising_factor:.3f}" in notes
    assert f"{by[('μr = 100 (paper)', 1.0)].speed:.2g} m/s" in notes


def test_force_maps_symmetry_and_departure(maps_res):
    m = maps_res.maps["roi"]
    # +x and +y at 1 A: the maps are symmetric under swapping x and y
    np.testing.assert_allclose(m.speed, m.speed.T, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(m.grad_b2[..., 0], m.grad_b2[..., 1].T, rtol=1e-9, atol=1e-12)
    # +x coil alone: on its own axis (y = 0) the exact force is the paper's Eq 10 force
    mid = maps_res.maps["reservoir"].grid.size // 2
    assert maps_res.maps["reservoir"].grid[mid] == 0.0
    np.testing.assert_allclose(
        maps_res.exact_force[0][:, mid], maps_res.paper_force[0][:, mid], rtol=1e-9
    )
    # one coil: small departure over the ROI; two perpendicular coils: the cross term dominates
    assert maps_res.departure[("roi", "+x at 1 A")][0] < 0.1
    assert maps_res.departure[("roi", "+x and +y at 1 A")][0] > 0.3
    assert set(maps_res.departure) == {
        (r, c) for r in ("reservoir", "roi") for c in force_maps.CASES
    }
    for mx, med in maps_res.departure.values():
        assert 0 <= med <= mx
    t = force_maps.tables(maps_res)
    check_tables(t)
    assert len(t["fig04b_maps_roi"]["x_mm"]) == 81
    assert set(maps_section.figures(maps_res)) == {
        "fig04b_maps_reservoir", "fig04b_maps_roi", "fig04b_model_departure", "fig04b_core_factor"
    }  # fmt: skip


def test_force_maps_gradient_matches_the_array(maps_res):
    """The maps' ∇B² equals CoilArray.grad_b2 for the same currents (one implementation)."""
    grid = maps_res.maps["roi"].grid
    pts = np.stack([*np.meshgrid(grid, grid, indexing="ij"), np.zeros((grid.size,) * 2)], -1)
    cur = np.array(force_maps.CASES[force_maps.MAP_CASE])
    g = maps_res.params.array.grad_b2(pts, cur)
    np.testing.assert_allclose(maps_res.maps["roi"].grad_b2, g[..., :2], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("kw", "name"), [({"reservoir_half": 1e-3, "roi_half": 2e-3, "n": 3}, "roi_half"),
                                          ({"n": 1}, "n"), ({"n_core": 1}, "n_core"),
                                          ({"core_z_max": 0.0}, "core_z_max")])  # fmt: skip
def test_force_maps_rejects_bad_input(kw, name):
    with pytest.raises(ParameterError, match=name):
        force_maps.Params(**kw)


# --- planning (Fig 6) ---------------------------------------------------------------


@pytest.fixture(scope="module")
def plan_res():
    return planning.run(planning.Params(scene="paper", repeats=2, n_grid=5, n_samples=11))


def test_planning_rows(plan_res):
    rows, notes = plan_section.section(plan_res)
    q = by_quantity(rows)
    assert q["status"].ours == "reached"
    assert not any("duration ratio" in k for k in q)  # no input reported as a result
    assert q["path length"].ours == pytest.approx(plan_res.result.length * 1e3)
    assert "2 runs" in q["planning time (median)"].note
    for key, v in paper.PAPER_SPEEDS.items():
        row = q[f"trajectory duration at {v * 1e6:g} µm/s ({key})"]
        # a constant-speed reference lasts at least length / speed
        assert row.ours >= plan_res.result.length / v * 0.999
    assert f"α = {plan_res.apf.alpha:g} m²" in notes
    assert plan_res.scene.description in notes


def test_planning_takes_a_scene_file_and_tables(plan_res):
    res = planning.run(planning.Params(scene=scene_path("straight"), repeats=1, n_grid=5))
    assert res.scene.name == "straight" and "`straight`" in plan_section.section(res)[1]
    t = planning.tables(plan_res)
    check_tables(t)
    assert len(t["fig06a_repulsive_potential"]["x_mm"]) == 25
    ref = t["reference_trajectories"]
    np.testing.assert_allclose(
        np.array(ref["speed_um_s"]), [v * 1e6 for v in paper.PAPER_SPEEDS.values()]
    )
    # the paper's way (one point per period) lasts (n − 1) periods
    n = plan_res.result.path.shape[0]
    np.testing.assert_allclose(
        ref["duration_by_period_s"], (n - 1) * np.array(ref["sample_period_s"]), rtol=1e-9
    )
    assert list(plan_section.figures(plan_res)) == ["fig06_planning"]


@pytest.mark.parametrize(("kw", "name"), [({"repeats": 0}, "repeats"), ({"n_grid": 1}, "n_grid"),
                                          ({"half_width": 0.0}, "half_width"),
                                          ({"n_samples": 1}, "n_samples"), ({"scene": 3}, "scene")])  # fmt: skip
def test_planning_rejects_bad_input(kw, name):
    with pytest.raises(ParameterError, match=name):
        planning.Params(**kw)
