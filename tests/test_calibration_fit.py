"""Plant calibration: protocol, fit, calibration file, gaussmeter path, CLI.

The fit is checked against datasets made by an independent forward simulation: the
particle integrated with the exact first-order step (mass and drag, sub-steps) under a
true plant whose coils differ (:class:`~magcarrier.rig.boards.simulated_rig.CoilGainPlant`),
a drift, detector noise and a camera latency, the currents quantised like the
firmware's PWM; the fit must return the gains, the latency exactly and the drift.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.control.plant import exact_step
from magcarrier.control.simulator import System, physical_core_factor
from magcarrier.rig.boards.simulated_rig import CoilGainPlant, SimRig, SimRigOptions
from magcarrier.rig.calibration.calibration_protocol import (
    CalibrationProtocol,
    DetectionTracker,
    ProtocolController,
    calibration_loop_config,
)
from magcarrier.rig.calibration.field_fit import fit_field, read_field_csv
from magcarrier.rig.calibration.plant_calibration import (
    CalibratedCoils,
    PlantCalibration,
    load_calibration,
)
from magcarrier.rig.calibration.plant_fit import (
    CalibrationDataError,
    FitOptions,
    applied_duties,
    fit_plant,
)
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.rig.run.dataset import Recorder, load
from magcarrier.validation import ParameterError

CF = physical_core_factor()
GAINS = np.array([0.86, 0.97, 0.81, 1.04])
DRIFT_V = np.array([4e-6, -2.5e-6])
DRIFT_A = np.array([[-0.05, 0.01], [0.0, -0.04]])


def _schedule(n_frames: int, skip: tuple[int, ...] = ()) -> np.ndarray:
    """Duties (n, 4): each coil pulsed in turn at a PWM-exact duty, 12 on / 12 off."""
    coils = CoilCalibration.from_spec()
    d = np.zeros((n_frames, 4))
    levels = (14, 23)  # PWM counts: ≈ 0.16 and 0.26 A
    k = 0
    for start in range(10, n_frames - 24, 24):
        coil = k % 4
        if coil not in skip:
            d[start : start + 12, coil] = levels[(k // 4) % 2] / 255
        k += 1
    assert np.all(coils.currents(d) < 0.3)
    return d


def _synthetic(
    tmp_path,
    *,
    latency=1,
    seed=0,
    n_frames=1500,
    duties=None,
    found=None,
    gains=GAINS,
    noise=0.35e-6,
    stuck=False,
    glitch=None,
):
    """Record a calibration dataset made by the forward simulation described above."""
    rng = np.random.default_rng(seed)
    system = System.build("full", "paper", core_factor=CF)
    plant = CoilGainPlant(system.plant, gains)
    coils = CoilCalibration.from_spec()
    d = _schedule(n_frames) if duties is None else duties
    fps, sub = 30.0, 8
    pos, vel = np.zeros(2), np.zeros(2)
    exposed = [pos.copy()]
    h = 1.0 / fps / sub
    for k in range(1, n_frames):
        cur = coils.currents(applied_duties(d[k - 1]))  # set after frame k-1
        for _ in range(sub):
            f = plant.force(pos, cur) + plant.drag * (DRIFT_V + DRIFT_A @ pos)
            pos, vel = exact_step(pos, vel, f, h, plant.mass, plant.drag)
        exposed.append(pos.copy())
    exposed = np.zeros((n_frames, 2)) if stuck else np.array(exposed)
    shown = np.vstack([np.repeat(exposed[:1], latency, axis=0), exposed])[:n_frames]
    det = shown + noise * rng.standard_normal(shown.shape)
    if glitch is not None:  # one frame's detection far off (debris, a reflection)
        det[glitch] += 40e-6
    ok = np.ones(n_frames, bool) if found is None else found
    meta = {
        "kind": "calibration",
        "coils": coils.to_dict(),
        "calibration": {"pixel_size": 7e-6},
        "model": {"core_factor": CF},
    }
    rec = Recorder(tmp_path / "runs", "synthetic", meta)
    names = ("duty_px", "duty_mx", "duty_py", "duty_my")
    for k in range(n_frames):
        row = {"t_s": k / fps, "frame_index": k, "found": bool(ok[k])}
        if ok[k]:
            row.update(det_x_m=det[k, 0], det_y_m=det[k, 1], det_radius_px=7.14)
        row.update({n: d[k, j] for j, n in enumerate(names)})
        rec.write(row)
    return rec.close("reached")


@pytest.mark.slow
@pytest.mark.parametrize("latency", [0, 3])
def test_fit_recovers_gains_latency_and_drift(tmp_path, latency):
    fit = fit_plant(_synthetic(tmp_path, latency=latency, seed=latency, glitch=700))
    c = fit.calibration
    g = np.asarray(c.core_factors) / CF
    se = np.asarray(c.core_factors_se) / CF
    assert c.latency_frames == latency
    assert np.all(np.abs(g - GAINS) / GAINS < 0.01), g
    assert np.all(np.abs(g - GAINS) < 4 * se), (g - GAINS) / se
    assert np.all(se / GAINS < 0.01)
    np.testing.assert_allclose(c.drift_velocity, DRIFT_V, atol=5e-7)
    a_err = np.abs(np.reshape(c.drift_gradient, (2, 2)) - DRIFT_A)
    assert np.all(a_err < 4 * np.reshape(c.drift_gradient_se, (2, 2))), a_err
    assert fit.latency_margin > 1.5
    assert c.source["fit"]["outlier_pairs_dropped"] >= 2  # the glitch's two velocities
    assert fit.verdict in ("good", "fair")
    assert c.particle_radius == pytest.approx(7.14 * 7e-6)
    assert fit.rms_residual < 3 * np.sqrt(2) * 0.35e-6 * 30  # differenced detector noise


@pytest.mark.slow
def test_fit_errors_name_what_is_missing(tmp_path):
    n = 600
    with pytest.raises(CalibrationDataError, match="never moved"):
        fit_plant(_synthetic(tmp_path, n_frames=n, stuck=True))  # coils pulsed, particle stuck
    with pytest.raises(CalibrationDataError, match=r"coil\(s\) -y never pulsed"):
        fit_plant(_synthetic(tmp_path, duties=_schedule(n, skip=(3,)), n_frames=n))
    found = np.ones(n, bool)
    found[200:] = False
    with pytest.raises(CalibrationDataError, match="particle lost: detected in 200 of 600"):
        fit_plant(_synthetic(tmp_path, n_frames=n, found=found))
    with pytest.raises(CalibrationDataError, match="at least 100 are needed"):
        fit_plant(_synthetic(tmp_path, n_frames=50))


def test_fit_options_are_validated():
    with pytest.raises(ParameterError, match="max_latency"):
        FitOptions(max_latency=11)
    with pytest.raises(ParameterError, match="min_found"):
        FitOptions(min_found=0.0)
    with pytest.raises(ParameterError, match="min_frames"):
        FitOptions(min_frames=3)
    with pytest.raises(ParameterError, match="hac_lags"):
        FitOptions(hac_lags=31)
    with pytest.raises(ParameterError, match="outlier_sigma"):
        FitOptions(outlier_sigma=1.0)


def test_applied_duties_match_the_firmware_pwm():
    # the stand-in firmware's rule: round(duty * 65535), then (wire + 128) // 257 / 255
    d = np.array([0.0, 0.5 / 255, 1.49 / 255, 100.51 / 255])
    wire = np.rint(d * 65535)
    np.testing.assert_array_equal(applied_duties(d), (wire + 128) // 257 / 255)
    assert applied_duties(np.ones(4)).max() <= 1.0


def test_calibration_file_round_trip_and_errors(tmp_path):
    cal = PlantCalibration(
        core_factors=(5.0, 5.5, 4.8, 6.0),
        model_core_factor=CF,
        latency_frames=2,
        drift_velocity=(1e-6, 0.0),
        drift_cubic=(-50.0, 0.0),
        core_factors_se=(0.01, 0.01, 0.02, 0.01),
        source={"dataset": "x"},
    )
    path = cal.save(tmp_path / "cal.json")
    back = load_calibration(path)
    assert back == cal
    doc = json.loads(path.read_text())
    assert doc["core_factors"]["unit"] == "1" and doc["latency_frames"]["unit"] == "frames"
    np.testing.assert_allclose(back.drift([1e-3, 0.0]), [1e-6 - 50.0 * 1e-9, 0.0])
    with pytest.raises(ParameterError, match="core_factors"):
        PlantCalibration(core_factors=(1.0, -1.0, 1.0, 1.0), model_core_factor=CF)
    with pytest.raises(ParameterError, match="latency_frames"):
        PlantCalibration(core_factors=(1.0,) * 4, model_core_factor=CF, latency_frames=11)
    with pytest.raises(ParameterError, match="format"):
        PlantCalibration.from_dict({"format": "something else"})
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ParameterError, match="readable JSON"):
        load_calibration(bad)


def test_calibrated_coils_give_the_model_force_on_the_true_plant():
    """Model-equivalent currents through the calibration = the model's force on the truth."""
    system = System.build("full", "paper", core_factor=CF)
    truth = CoilGainPlant(system.plant, GAINS)
    cal = PlantCalibration(core_factors=tuple(CF * GAINS), model_core_factor=CF)
    coils = cal.coils(CoilCalibration.from_spec())
    assert isinstance(coils, CalibratedCoils)
    i_model = np.array([0.2, 0.0, 0.1, 0.0])
    duty = coils.duties(i_model)
    physical = CoilCalibration.from_spec().currents(duty)
    xy = np.array([0.4e-3, -0.3e-3])
    np.testing.assert_allclose(
        truth.force(xy, physical), system.plant.force(xy, i_model), rtol=1e-12
    )
    np.testing.assert_allclose(coils.currents(duty), i_model, rtol=1e-12)
    with pytest.raises(ParameterError, match="gains"):
        CalibratedCoils(gains=(1.0, 0.0, 1.0, 1.0))


def test_protocol_schedule_and_controller():
    p = CalibrationProtocol()
    assert p.duration_s <= 90.0  # the target: a calibration run within 90 s of rig time
    table = p.pulses()
    assert table["coil"].size == p.n_pulses == 5 * 4 * 2
    assert set(table["coil"]) == {0, 1, 2, 3}
    ref = p.reference()
    on = table["t_on_s"][7] + 0.1
    np.testing.assert_allclose(ref.at(on)[0], [table["x_m"][7], table["y_m"][7]])
    ctl = ProtocolController(p)
    state = ctl.init_state((2,))
    u_seen = []
    for k in range(int(p.duration_s * 30)):
        r = ref.at(k / 30)[0]
        state, u = ctl.step(state, r, r, 1 / 30)
        u_seen.append(u)
        if state.pulse >= 0:
            row = state.pulse
            expect = np.zeros(2)
            axis, sign = divmod(int(table["coil"][row]), 2)
            expect[axis] = table["current_A"][row] * (-1 if sign else 1)
            np.testing.assert_allclose(u, expect)
    assert {s for s in np.round(np.abs(np.array(u_seen)).max(axis=1), 3)} >= {0.15, 0.25}
    assert CalibrationProtocol.from_dict(p.to_dict()) == p
    assert calibration_loop_config(p).max_error == 2e-3


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"currents": (0.0,)}, "currents"),
        ({"currents": (0.7,)}, "currents"),
        ({"positions": ((5e-3, 0.0),)}, "positions"),
        ({"positions": ()}, "positions"),
        ({"pulse_s": 3.0}, "pulse_s"),
        ({"settle_s": 0.0}, "settle_s"),
    ],
)
def test_protocol_is_validated(kw, name):
    with pytest.raises(ParameterError, match=name):
        CalibrationProtocol(**kw)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"fps": 0.0}, "fps"),
        ({"board": "arduino"}, "board"),
        ({"latency_frames": 11}, "latency_frames"),
        ({"seed": -1}, "seed"),
        ({"core_factor": -2.0}, "core_factor"),
        ({"truth": "file.json"}, "truth"),
        ({"start": (1.0,)}, "start"),
    ],
)
def test_simrig_options_are_validated(kw, name):
    with pytest.raises(ParameterError, match=name):
        SimRigOptions(**kw)


def test_simrig_rejects_unknown_options():
    from magcarrier.planning.trajectory import Trajectory

    with pytest.raises(ParameterError, match="latency"):
        SimRig(Trajectory.hold((0.0, 0.0)), latency=2)


@pytest.mark.e2e
def test_simrig_calibration_run_recovers_its_truth(tmp_path):
    """The whole path: protocol through the loop on a simulated rig with an unseen truth."""
    truth = PlantCalibration(
        core_factors=tuple(CF * np.array([0.9, 1.05, 0.85, 1.0])),
        model_core_factor=CF,
        latency_frames=2,
        drift_velocity=(3e-6, 0.0),
    )
    proto = CalibrationProtocol(positions=((0.0, 0.0),), currents=(0.25,), lead_s=0.5)
    traj = proto.reference()
    lockstep = {"watchdog_timeout_s": 2.0, "link_timeout_s": 0.5}  # load-independent
    with SimRig(traj, truth=truth, board="standin", seed=5, **lockstep) as rig:
        rec = Recorder(
            tmp_path, "cal", {"kind": "calibration", **rig.meta(), "model": {"core_factor": CF}}
        )
        res = rig.build_loop(
            traj,
            ProtocolController(proto),
            recorder=rec,
            config=calibration_loop_config(proto),
            tracker=DetectionTracker(),
        ).run()
    # a loaded machine can stall the lockstep loop past the firmware's 200 ms watchdog
    assert res.outcome in ("reached", "reached_with_faults")
    ds = load(res.path)
    assert ds.meta["simulation"]["truth"]["latency_frames"]["value"] == 2
    fit = fit_plant(ds)
    c = fit.calibration
    assert c.latency_frames == 2
    np.testing.assert_allclose(c.core_factors, truth.core_factors, rtol=0.02)


@pytest.mark.slow
def test_cli_calibrate_dataset_and_errors(tmp_path, capsys):
    path = _synthetic(tmp_path, latency=1)
    out = tmp_path / "cal.json"
    code = main(["rig", "calibrate", "--dataset", str(path), "--output", str(out)])
    _, err = capsys.readouterr()
    assert code == 0, err
    cal = load_calibration(out)
    assert cal.latency_frames == 1
    assert "verdict" in err and "coil +x" in err
    bad = _synthetic(tmp_path, n_frames=300, stuck=True)
    code = main(["rig", "calibrate", "--dataset", str(bad)])
    _, err = capsys.readouterr()
    assert code == 2 and "never moved" in err and "Traceback" not in err
    code = main(["rig", "run", "--sim", "--scene", "paper", "--speed", "5e-5",
                 "--calibration", str(tmp_path / "missing.json")])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2 and "calibration" in err and "readable JSON" in err


def _field_csv(tmp_path, factors, noise=0.01, coils=(0, 1, 2, 3), seed=0):
    from magcarrier.physics.coil import Coil

    rng = np.random.default_rng(seed)
    lines = ["coil,distance_mm,offset_mm,current_A,field_mT"]
    labels = ("+x", "-x", "+y", "-y")
    for k in coils:
        coil = Coil(core_factor=factors[k])
        for dist in (3.0, 6.0, 10.0, 15.0):
            for off in (0.0, 2.0):
                for cur in (0.5, 1.0):
                    b = np.linalg.norm(coil.field([off * 1e-3, 0.0, dist * 1e-3], cur))
                    b *= 1 + noise * rng.standard_normal()
                    lines.append(f"{labels[k]},{dist},{off},{cur},{b * 1e3:.6g}")
    path = tmp_path / "field.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_field_fit_recovers_core_factors(tmp_path):
    factors = np.array([5.2, 6.1, 4.7, 5.6])
    fit = fit_field(read_field_csv(_field_csv(tmp_path, factors)))
    assert np.all(np.abs(fit.core_factors - factors) < 4 * fit.core_factors_se)
    assert np.all(fit.core_factors_se / factors < 0.01)
    assert fit.verdict == "good"
    cal = fit.to_calibration(CF)
    np.testing.assert_allclose(cal.core_factors, fit.core_factors)


def test_field_fit_errors(tmp_path, capsys):
    p = tmp_path / "f.csv"
    p.write_text("coil,distance_mm,field_mT\n+x,5,1\n")
    with pytest.raises(ParameterError, match="columns"):
        read_field_csv(p)
    p.write_text("coil,distance_mm,current_A,field_mT\n+x,five,1,1\n")
    with pytest.raises(ParameterError, match="line 2"):
        read_field_csv(p)
    p.write_text("coil,distance_mm,current_A,field_mT\n+z,5,1,1\n")
    with pytest.raises(ParameterError, match="line 2"):
        read_field_csv(p)
    fit = fit_field(read_field_csv(_field_csv(tmp_path, np.ones(4) * 5, coils=(0, 1, 2))))
    assert fit.verdict == "poor" and "no readings of coil(s) -y" in fit.problems[0]
    with pytest.raises(ParameterError, match="all four coils"):
        fit.to_calibration(CF)
    code = main(["rig", "calibrate", "--field", str(tmp_path / "field.csv")])
    _, err = capsys.readouterr()
    assert code == 2 and "all four coils" in err


def test_experiment_params_and_report_from_a_result():
    from types import SimpleNamespace

    from magcarrier.experiments import rig_calibration as rc
    from magcarrier.reporting.sections import rig_calibration as shown

    with pytest.raises(ParameterError, match="factor_range"):
        rc.Params(factor_range=(1.1, 0.9))
    with pytest.raises(ParameterError, match="n_trials"):
        rc.Params(n_trials=0)
    assert rc.Params.for_mode(True).protocol == rc.QUICK_PROTOCOL
    true = np.array([[5.0, 5.5, 4.5, 6.0], [4.8, 5.2, 5.9, 4.4]])
    fitted = true * np.array([[1.001, 0.999, 1.0, 1.002], [1.0, 1.08, 1.0, 1.0]])
    se = np.full_like(true, 0.01)
    t = np.linspace(0, 1, 30)
    example = SimpleNamespace(t=t, measured=np.zeros((30, 2)), predicted=np.zeros((30, 2)))
    res = rc.Result(
        params=rc.Params(n_trials=3, n_seeds=3),  # closed-loop draws <= trials
        true=true,
        fitted=fitted,
        se=se,
        true_latency=np.array([1, 2]),
        fitted_latency=np.array([1, 3]),
        rig_time_s=np.array([71.0, 72.0]),
        verdicts=["good", "good"],
        example=example,
        ise_mm2s={
            "uncalibrated": np.array([2.0, 2.2, 1.8]),
            "calibrated": np.array([1.0, 1.1, 0.9]),
        },
        sse_um={"uncalibrated": np.array([3.0, 3.0, 3.0]), "calibrated": np.array([3.0, 2.7, 3.3])},
    )
    s = rc.summary(res)
    assert s["trials_ok_fraction"] == 0.5  # trial 1 has coil -x 8 % off
    assert s["coil_ok_fraction_min"] == 0.5
    np.testing.assert_allclose(res.coil_ok_fraction, [1.0, 0.5, 1.0, 1.0])
    assert s["latency_exact_fraction"] == 0.5
    assert s["ise_change_pct"] == pytest.approx(-50.0)
    lo, hi = s["ise_change_ci95_pct"]
    assert lo <= -50.0 <= hi
    rows, notes = shown.section(res)
    assert rows[0].ours == "50%" and "-50.0" in notes
    tab = rc.tables(res)
    assert tab["rig_calibration_trials"]["fitted_-x"][1] == pytest.approx(5.2 * 1.08)


def test_detection_tracker_follows_detections():
    tr = DetectionTracker(max_misses=2)
    assert tr(0.0, None).lost
    tr(0.1, np.array([1e-3, 0.0]))
    e = tr(0.2, np.array([1.1e-3, 0.0]))
    np.testing.assert_allclose(e.position, [1.1e-3, 0.0])
    np.testing.assert_allclose(e.velocity, [1e-3, 0.0])
    assert not tr(0.3, None).lost and not tr(0.4, None).lost and tr(0.5, None).lost
    with pytest.raises(ParameterError, match="max_misses"):
        DetectionTracker(0)
