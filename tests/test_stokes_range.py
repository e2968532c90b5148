"""The particle's Reynolds number (Eq 11) is measured in every run and said when it leaves
Stokes drag's range: the peak against a loop over the ticks, the coefficient against the
closed form 2ρr/η of the simulated (true) particle, a warning only where the bound is
passed, and the command line's and the sweep's notes."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from magcarrier import System, Trajectory, simulate
from magcarrier.cli import main
from magcarrier.cli.sweep import _outside_stokes
from magcarrier.control.disturbances import Mismatch
from magcarrier.control.gains import GAINS_DIR, controller_from_gains, load_gains
from magcarrier.control.metrics import peak_reynolds
from magcarrier.exceptions import StokesWarning
from magcarrier.physics.particle import STOKES_RE_MAX
from magcarrier.planning.scene import scene_path
from magcarrier.validation import ParameterError

REF = Trajectory.from_path([[0.0, 0.0], [1e-3, 0.0]], speed=1e-3)
WATER = (998.2, 1e-3)  # kg/m³, Pa·s: Particle's defaults, written out


def _by_hand(t, vel, t_end, coef):
    """The peak by a loop over runs and ticks (no masking arithmetic)."""
    out = []
    for j in range(vel.shape[1]):
        best = 0.0
        for k in range(t.size):
            v = float(np.sqrt(vel[k, j, 0] ** 2 + vel[k, j, 1] ** 2))
            if t[k] <= t_end[j] and np.isfinite(v):
                best = max(best, v)
        out.append(coef * best)
    return np.array(out)


def test_peak_is_the_largest_speed_inside_the_window_times_the_coefficient():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 2.0, 41)
    vel = rng.normal(0.0, 1e-3, (41, 3, 2))
    vel[30, 0] = [5.0, 0.0]  # fast, but after run 0's window
    vel[10, 1] = [np.nan, 0.0]  # a non-finite tick is left out
    t_end = np.array([1.0, 2.0, 0.0])
    got = peak_reynolds(t, vel, t_end, 99.8)
    np.testing.assert_allclose(got, _by_hand(t, vel, t_end, 99.8), rtol=1e-12)
    assert got[0] < 1.0  # the 5 m/s tick is outside [0, 1] s
    np.testing.assert_allclose(peak_reynolds(t, 3 * vel, t_end, 99.8), 3 * got, rtol=1e-12)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ParameterError, match="reynolds_per_speed"):
            peak_reynolds(t, vel, t_end, bad)


@pytest.mark.parametrize("diameter", [0.0, -0.5, 1.0])
def test_the_coefficient_is_the_true_particles_and_the_peak_its_fastest_tick(diameter):
    system = System.build("paper", mismatch=Mismatch(diameter=diameter))
    _, gains = load_gains(GAINS_DIR / "pid_tuned.json")
    ctrl = controller_from_gains("pid", gains, System.build("paper"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StokesWarning)
        res = simulate(REF, ctrl, system, settle_time=0.5, engine="numpy")
    rho, eta = WATER
    r_true = 50e-6 * (1.0 + diameter)
    assert res.info["reynolds_per_speed"] == pytest.approx(2 * rho * r_true / eta, rel=1e-12)
    m = res.metrics()
    expected = _by_hand(res.t, res.vel, res.t_end, 2 * rho * r_true / eta)
    np.testing.assert_allclose(m.reynolds, expected, rtol=1e-9)
    assert m.summary(0)["reynolds_max"] == pytest.approx(expected[0], rel=1e-9)


def test_a_tracked_run_stays_in_range_and_is_not_warned_about():
    system = System.build("paper")
    ctrl = controller_from_gains("pid", load_gains(GAINS_DIR / "pid_tuned.json")[1], system)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StokesWarning)
        res = simulate(REF, ctrl, system, settle_time=0.5)
    peak = res.metrics().reynolds[0]
    # tracking 1 mm/s: Re of a 100 µm bead near 1 mm/s is about 0.1 (the paper's bound)
    assert 0.01 < peak < STOKES_RE_MAX


def test_an_overdriven_bead_passes_the_bound_and_is_warned_about_once_per_line():
    """A bead of 4x the model's diameter under the PID tuned for the model: the force
    grows as r³ and the drag as r, so each ampere moves it 16x faster than the controller
    expects; it is driven to speeds where Re is in the tens, and the warning says that its
    drag model does not hold (the same text each time: said once for the calling line)."""
    model = System.build("paper")
    truth = System.build("paper", mismatch=Mismatch(diameter=3.0))
    ctrl = controller_from_gains("pid", load_gains(GAINS_DIR / "pid_tuned.json")[1], model)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(3):
            res = simulate(REF, ctrl, truth, settle_time=0.5, engine="numpy")
    stokes = [w for w in caught if issubclass(w.category, StokesWarning)]
    assert len(stokes) == 1 and stokes[0].filename == __file__  # points at the caller
    assert "Stokes drag" in str(stokes[0].message) and "Metrics.reynolds" in str(stokes[0].message)
    peak = res.metrics().reynolds[0]
    assert peak > 10 * STOKES_RE_MAX
    # bounded by the speed the current limit gives the true bead on both axes at once
    per_ampere = 1.0 / System.build("paper", particle=truth.particle).output_scale  # m/s/A
    v_max = np.sqrt(2) * truth.output_limit * per_ampere
    assert peak <= float(truth.particle.reynolds(v_max)) * (1 + 1e-9)


def test_the_simulate_command_reports_the_peak_and_notes_a_run_beyond_the_bound(capsys, tmp_path):
    argv = ["simulate", "--scene", str(scene_path("paper")), "--controller", "pid",
            "--speed", "1e-3", "--settle", "1", "--json"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr()
    assert 0 < json.loads(out.out)["reynolds_max"] < STOKES_RE_MAX
    assert "Reynolds" not in out.err
    doc = json.loads((GAINS_DIR / "pid_tuned.json").read_text())
    doc["gains"]["kp"] = 1e4
    fast = tmp_path / "fast.json"
    fast.write_text(json.dumps(doc))
    code = main([*argv, "--gains", str(fast)])
    out = capsys.readouterr()
    assert code == 3  # stopped: it left the reservoir
    peak = json.loads(out.out)["reynolds_max"]
    assert peak > STOKES_RE_MAX
    assert f"Reynolds number (Eq 11) reached at least {peak:.3g}" in out.err  # stopped
    # a 400 µm bead tracked to the end (not stopped) passes the bound: its own peak
    code = main(["simulate", "--scene", "straight", "--controller", "pid", "--speed", "1e-3",
                 "--settle", "1", "--json", "--diameter-um", "400"])  # fmt: skip
    out = capsys.readouterr()
    peak = json.loads(out.out)["reynolds_max"]
    assert code in (0, 1) and peak > STOKES_RE_MAX
    assert f"Reynolds number (Eq 11) reached {peak:.3g}, beyond" in out.err
    assert "Traceback" not in out.err and "StokesWarning" not in out.err


def test_the_sweep_counts_the_rows_beyond_the_bound_and_says_so():
    from magcarrier.reporting.sections.robustness import _stokes_note
    from magcarrier.sweep.summary import stokes_range

    table = pd.DataFrame(
        {"reynolds_max": [0.05, 3.0, 0.2, 40.0, 1.0],
         "outcome": ["ok", "left_reservoir", "ok", "ok", "ok"]}
    )  # fmt: skip
    st = stokes_range(table)
    assert (st.runs, st.over, st.over_stopped, st.peak) == (5, 2, 1, 40.0)  # 1.0 is in range
    note = _outside_stokes(table)
    assert note.startswith("2 of 5 runs") and "up to 40" in note and "1 of them stopped" in note
    (para,) = _stokes_note(table)
    assert para.startswith("2 of 5 runs passed") and "the run monitor stopped 1 of them" in para
    inside = table.iloc[[0, 2, 4]]
    assert _outside_stokes(inside) == ""
    assert _stokes_note(inside) == [
        "Every run stayed within Stokes drag's range: the particle's peak Reynolds number "
        "(Eq 11) is at most 1 over the logged frames (the bound: 1; a run the monitor "
        "stopped is counted up to its stop)."
    ]
    before = pd.DataFrame({"sse_um": [1.0]})  # a table written before the column
    assert stokes_range(before) is None and stokes_range(table.iloc[:0]) is None
    assert _outside_stokes(before) == "" and _stokes_note(before) == []


def test_the_fig8_notes_say_whether_the_tests_stay_in_range():
    from types import SimpleNamespace

    from magcarrier.reporting.sections.tracking_sim import _reynolds

    def tests(*peaks):
        return SimpleNamespace(tests=[
            SimpleNamespace(label=k, metrics=SimpleNamespace(reynolds=np.array([p])))
            for k, p in zip("ABC", peaks, strict=True)
        ])  # fmt: skip

    inside = _reynolds(tests(0.03, 0.05, 0.08))
    assert "0.03-0.08" in inside and "within Stokes drag's range" in inside
    assert "and under the paper's Re < 0.1" in inside
    beyond = _reynolds(tests(0.03, 2.5, 0.2))
    assert "beyond Stokes drag's range (≤ 1) in B," in beyond and "not under" in beyond
    none = SimpleNamespace(
        tests=[SimpleNamespace(label="A", metrics=SimpleNamespace(reynolds=None))]
    )
    assert _reynolds(none) == ""
