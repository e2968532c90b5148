"""The notebooks' report modules (``magcarrier.experiments``): rows carry the paper's values,
units and ratios are right, notes quote the key numbers, bad input is rejected."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magcarrier import paper
from magcarrier.artifacts import save_tables
from magcarrier.control.simulator import System
from magcarrier.experiments import (
    coil_field,
    curve_fit,
    force_maps,
    planning,
    steady_state,
    tracking_sim,
    vision,
)
from magcarrier.experiments.control_runs import (
    FIG8_PAPER_ISE,
    FIG15_PAPER_SSE_UM,
    FIG15_SPEEDS,
    Fig15Row,
    fig8,
    gain_set,
)
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import FitRange, axial_db2_dx, fit_eq9
from magcarrier.physics.particle import Particle
from magcarrier.planning.scene import Scene, scene_path
from magcarrier.planning.trajectory import PAPER_SPEEDS
from magcarrier.reporting.report import Row
from magcarrier.validation import ParameterError


def _by_quantity(rows: list[Row]) -> dict[str, Row]:
    return {r.quantity: r for r in rows}


def _check_tables(tables: dict) -> None:
    for name, cols in tables.items():
        lengths = {len(np.asarray(v)) for v in cols.values()}
        assert len(lengths) == 1, (name, lengths)


# --- coil_field (Fig 3) -------------------------------------------------------------


@pytest.fixture(scope="module")
def coil_res():
    return coil_field.run(current=0.8, n_axis=41, n_grid=7)


def test_coil_field_rows_follow_eq8_and_scale_with_current_squared(coil_res):
    rows, notes = coil_field.section(coil_res)
    q = _by_quantity(rows)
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
    assert "μr = 100" in notes


def test_coil_field_table_units(coil_res, tmp_path):
    t = coil_field.tables(coil_res)["fig03_axial_field"]
    np.testing.assert_allclose(t["x_mm"][-1], 50.0)
    np.testing.assert_allclose(
        t["dB2_dx_T2_per_m"], 2 * t["B_exact_mT"] * 1e-3 * t["dB_dx_T_per_m"]
    )
    paths = save_tables(tmp_path, coil_field.tables(coil_res))
    assert [p.name for p in paths] == ["fig03_axial_field.csv"]
    assert paths[0].read_text().splitlines()[0].startswith("x_mm")


@pytest.mark.parametrize(("kw", "name"), [({"current": 0.0}, "current"), ({"n_axis": 1}, "n_axis"),
                                          ({"z_max": -1.0}, "z_max"), ({"n_grid": 1}, "n_grid")])  # fmt: skip
def test_coil_field_rejects_bad_input(kw, name):
    with pytest.raises(ParameterError, match=name):
        coil_field.run(**kw)


# --- curve_fit (Fig 4 / Eq 9) -------------------------------------------------------


def test_curve_fit_rows_carry_the_papers_coefficients_and_b():
    fit = fit_eq9(Coil(), FitRange(0.0, 30e-3, 31))
    rows, notes = curve_fit.section(fit)
    coeff = [r for r in rows if r.quantity.startswith("coefficient")]
    assert [r.paper for r in coeff] == [float(c) for c in paper.EQ9_COEFFS_PAPER]
    np.testing.assert_allclose([r.ours for r in coeff], fit.coeffs_paper_units)
    # the paper's Eq 9 is ≈ 1.2× ours (the note says so): ratio of the leading terms
    assert 1 / 1.35 < coeff[0].ratio < 1 / 1.1
    q = _by_quantity(rows)
    assert q["b at 15 mm"].paper == paper.b_constant("paper")
    assert q["b at 15 mm"].ours == paper.b_constant("si")
    assert "0–30 mm" in q["R² of the cubic"].note and "31 samples" in q["R² of the cubic"].note
    assert "mT²/mm" in notes and "28 T²/m" in notes
    t = curve_fit.tables(fit)
    _check_tables(t)
    np.testing.assert_allclose(t["fig04_samples"]["residual_T2_per_m"], t["fig04_samples"]["dB2_dx_T2_per_m"] - t["fig04_samples"]["fit_T2_per_m"], atol=1e-9)  # fmt: skip


# --- force_maps ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def maps_res():
    return force_maps.run(n=9, n_core=5)


def test_force_maps_core_rows_obey_stokes_and_the_square_of_the_current(maps_res):
    particle = Particle()
    by = {(r.core, r.current): r for r in maps_res.core_rows}
    for core in ("μr = 100 (paper)", "demagnetisation estimate"):
        one, two = by[(core, 1.0)], by[(core, 2.0)]
        assert two.force == pytest.approx(4 * one.force)  # F ∝ I²
        assert one.speed == pytest.approx(float(particle.terminal_velocity(one.force)))
    rows, notes = force_maps.section(maps_res)
    speed_rows = [r for r in rows if r.quantity.startswith("terminal speed")]
    assert {r.paper for r in speed_rows} == {paper.SPEED_BOUND * 1e3}
    assert all(r.unit == "mm/s" for r in speed_rows)
    assert _by_quantity(rows)["core factor B/B_air at 15 mm"].paper == 100.0
    assert "μr = 100" in notes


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
    _check_tables(t)
    assert len(t["fig04b_maps_roi"]["x_mm"]) == 81


def test_force_maps_rejects_bad_input():
    with pytest.raises(ParameterError, match="roi_half"):
        force_maps.run(reservoir_half=1e-3, roi_half=2e-3, n=3)
    with pytest.raises(ParameterError, match="n"):
        force_maps.run(n=1)


# --- planning (Fig 6) ---------------------------------------------------------------


@pytest.fixture(scope="module")
def plan_res():
    return planning.run(Scene.load(scene_path("paper")), repeats=2)


def test_planning_rows_and_duration_ratio(plan_res):
    rows, notes = planning.section(plan_res)
    q = _by_quantity(rows)
    assert q["status"].ours == "reached"
    ratio = q["duration ratio 250 µm/s vs 1 mm/s"]
    assert ratio.paper == 4.0
    assert ratio.ratio == pytest.approx(1.0, rel=0.05)  # smooth start/stop: close to 4, not exactly
    assert q["path length"].ours == pytest.approx(plan_res.result.length * 1e3)
    assert "2 runs" in q["planning time (median)"].note
    for key, v in PAPER_SPEEDS.items():
        row = q[f"trajectory duration at {v * 1e6:g} µm/s ({key})"]
        # a constant-speed reference lasts at least length / speed
        assert row.ours >= plan_res.result.length / v * 0.999
    assert f"α = {plan_res.params.alpha:g} m²" in notes


def test_planning_tables(plan_res):
    t = planning.tables(plan_res, n_grid=5, n_samples=11)
    _check_tables(t)
    assert len(t["fig06a_repulsive_potential"]["x_mm"]) == 25
    ref = t["reference_trajectories"]
    np.testing.assert_allclose(
        np.array(ref["speed_um_s"]), [v * 1e6 for v in PAPER_SPEEDS.values()]
    )
    # the paper's way (one point per period) lasts (n − 1) periods
    n = plan_res.result.path.shape[0]
    np.testing.assert_allclose(
        ref["duration_by_period_s"], (n - 1) * np.array(ref["sample_period_s"]), rtol=1e-9
    )
    with pytest.raises(ParameterError, match="n_grid"):
        planning.tables(plan_res, n_grid=1)
    with pytest.raises(ParameterError, match="half_width"):
        planning.tables(plan_res, half_width=0.0)


def test_planning_rejects_zero_repeats():
    with pytest.raises(ParameterError, match="repeats"):
        planning.run(Scene.load(scene_path("paper")), repeats=0)


# --- tracking_sim (Fig 8) -----------------------------------------------------------


@pytest.fixture(scope="module")
def fig8_tests():
    return fig8(quick=True)[2]


def test_tracking_sim_rows_carry_the_papers_ise(fig8_tests):
    rows, notes = tracking_sim.section(fig8_tests)
    q = _by_quantity(rows)
    for t in fig8_tests:
        s = t.metrics.summary()
        assert q[f"ISE x, test {t.label}"].paper == FIG8_PAPER_ISE[t.label][0]
        assert q[f"ISE y, test {t.label}"].paper == FIG8_PAPER_ISE[t.label][1]
        assert q[f"ISE x, test {t.label}"].ours == s["ise_x_mm2s"]
        assert q[f"ISE x, test {t.label}"].unit == "mm²·s"
    a, b, _ = fig8_tests
    dur = q["reference duration, test B / test A"]
    assert dur.paper == 4 and dur.ours == pytest.approx(b.ref_duration / a.ref_duration)
    x, _ = (float(v) for v in q["ISE test B / test A (x, y)"].ours.split(" / "))
    assert x == pytest.approx(b.metrics.ise[0, 0] / a.metrics.ise[0, 0], abs=0.005)
    assert "ISE ∝ speed" in notes


def test_tracking_sim_tables_and_errors(fig8_tests):
    scale = System.build("paper").output_scale
    t = tracking_sim.tables(fig8_tests, scale)
    assert sorted(t) == ["fig08_A", "fig08_B", "fig08_C"]
    _check_tables(t)
    np.testing.assert_allclose(
        t["fig08_A"]["kp_x"] * scale, fig8_tests[0].result.gains["kp"][:, 0, 0]
    )
    with pytest.raises(ParameterError, match="scale"):
        tracking_sim.tables(fig8_tests, 0.0)
    with pytest.raises(ParameterError, match="tests"):
        tracking_sim.section(fig8_tests[:2])


# --- vision (Fig 11) ----------------------------------------------------------------


@pytest.fixture(scope="module")
def vision_res():
    return vision.run(n_frames=6, noise_levels=(3.0, 6.0), duration=1.0)


def test_vision_rows_units_and_consistency(vision_res):
    rows, notes = vision.section(vision_res)
    q = _by_quantity(rows)
    main = vision_res.main
    px = vision_res.config.calibration.pixel_size
    rms_px = q["centre RMS error, moderate noise (σ = 3 grey levels)"]
    assert rms_px.unit == "px" and rms_px.ours == main.rms_px
    assert q["centre RMS error, moderate noise"].ours == pytest.approx(main.rms_px * px * 1e6)
    # calibrated pixel size close to the true one
    cal = q["pixel size from the 100 µm particle"]
    assert cal.ours == pytest.approx(px * 1e6, rel=0.05)
    assert 0 <= q["frames with radius within 2 %"].ours <= 100
    assert [r.quantity for r in rows[-2:]] == [
        "centre RMS error at noise σ = 3",
        "centre RMS error at noise σ = 6",
    ]
    assert "7.0 µm/px" in notes


def test_vision_noise_summary_and_tables(vision_res):
    levels = vision.noise_summary(vision_res.sweep)
    assert [v.noise_std for v in levels] == [3.0, 6.0]
    assert all(0 <= v.found <= 1 and 0 <= v.radius_within <= 1 for v in levels)
    t = vision.tables(vision_res)
    _check_tables(t)
    np.testing.assert_allclose(t["noise_sweep"]["rms_centre_px"], [v.rms_px for v in levels])


def test_vision_rejects_bad_input(vision_res):
    with pytest.raises(ParameterError, match="noise_levels"):
        vision.run(n_frames=1, noise_levels=(6.0,), duration=1.0)
    with pytest.raises(ParameterError, match="duration"):
        vision.run(n_frames=1, duration=0.0)
    with pytest.raises(ParameterError, match="tolerance"):
        vision.radius_within(vision_res.main, 0.0)


# --- steady_state (Fig 15) ----------------------------------------------------------


def _row(
    sse, gains="hand", controller="pid", meniscus=True, diverged=False, scenario="paper model"
):
    n = len(sse)
    return Fig15Row(scenario, gains, controller, meniscus, FIG15_SPEEDS[:n], tuple(sse), (1e-3,) * n,
                    (True,) * n, (diverged,) * n, (0.1,) * n)  # fmt: skip


def test_runaway_and_per_speed_notes():
    ok = _row((150.0, 160.0, 170.0))
    assert not steady_state.is_runaway(ok)
    assert steady_state.per_speed_note(ok) == "per speed 150 / 160 / 170 µm"
    assert steady_state.sse_range(ok) == "1.5e+02–1.7e+02 µm"
    big = _row((1.0, 2.0, steady_state.RUNAWAY_UM * 2))
    assert steady_state.is_runaway(big) and steady_state.is_runaway(_row((1.0,), diverged=True))
    assert steady_state.sse_range(big) == "runaway"
    assert steady_state.sse_range(None) == "n/a"
    assert steady_state.find_row([ok], "paper model", "hand", "pid") is ok
    assert steady_state.find_row([ok], "paper model", "hand", "pid", meniscus=False) is None


@pytest.fixture(scope="module")
def steady_res():
    return steady_state.run(quick=True)


def test_steady_state_rows_carry_the_papers_sse(steady_res):
    # add a meniscus-off PID row: its paper cell is "—" (the paper has no such case)
    extra = _row((20.0,), meniscus=False)
    res = dataclasses.replace(steady_res, rows=[*steady_res.rows, extra])
    rows, notes = steady_state.section(res)
    assert (
        rows[-1].quantity
        == "PID SSE, linear part of the hand gains, paper model, no meniscus (min)"
    )
    assert rows[-1].ours == 20.0 and rows[-1].note == "per speed 20 µm"
    sse = [r for r in rows if "SSE" in r.quantity]
    on = [r for r in sse if "no meniscus" not in r.quantity]
    off = [r for r in sse if "no meniscus" in r.quantity]
    assert on
    assert {r.paper for r in on if r.quantity.startswith("A-NPID")} == {FIG15_PAPER_SSE_UM["anpid"]}
    assert {r.paper for r in on if r.quantity.startswith("PID")} == {FIG15_PAPER_SSE_UM["pid"]}
    assert {r.paper for r in off} == {"—"}
    # the meniscus rows: nN, 1/s, nN/mm, with the closed-form numbers of wall_meniscus
    wall, hand = steady_res.wall, gain_set("hand", "pid")
    assert rows[0].unit == "nN" and rows[0].ours == pytest.approx(np.linalg.norm(wall.force) * 1e9)
    assert rows[1].ours == wall.stiffness_rate
    assert f"{wall.stiffness_rate / hand['kp'] * 100:.0f} %" in rows[1].note
    lag = wall.ramp_lag(np.array(FIG15_SPEEDS), hand["ki"])
    assert " / ".join(f"{x * 1e6:.0f}" for x in lag) in rows[2].note
    # notes quote the meniscus force and the adapted k_i
    assert f"{np.linalg.norm(wall.force) * 1e9:.2f} nN" in notes
    assert "k_i rises from 0.2 to" in notes
    digest = steady_state.summary(steady_res).splitlines()
    assert digest[0].startswith("meniscus at the goal") and len(digest) == 1 + len(steady_res.rows)


def test_steady_state_tables(steady_res):
    t = steady_state.tables(steady_res)
    assert sorted(t) == ["fig15_sse"]  # the side studies run only in the full run
    _check_tables(t)
    n = sum(len(r.speeds) for r in steady_res.rows)
    assert len(t["fig15_sse"]["sse_um"]) == n
    np.testing.assert_allclose(np.unique(t["fig15_sse"]["speed_um_per_s"]), [58.0])


def test_steady_state_errors(steady_res):
    with pytest.raises(ParameterError, match="n_seeds"):
        steady_state.run(n_seeds=0)
    empty = dataclasses.replace(steady_res, runs={})
    with pytest.raises(ParameterError, match="runs"):
        steady_state.section(empty)
