"""Control experiment pieces: Fig 15 (meniscus stiffness, the study's rows) and Fig 13
from data (lag fit, start transient, generated text)."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.disturbances import Meniscus, apparent_weight
from magcarrier.experiments._common import planned
from magcarrier.experiments.steady_state import Fig15Scenario, fig15
from magcarrier.physics.particle import Particle
from magcarrier.validation import ParameterError

W = apparent_weight(Particle())


@pytest.mark.parametrize("p", [[4.4e-3, 0.3e-3], [-3.7e-3, 2.1e-3], [0.0, 0.0], [4.9e-3, -4.8e-3]])
def test_meniscus_stiffness_is_minus_the_force_jacobian(p):
    m = Meniscus(strength=1.3)
    p = np.array(p)
    h = 1e-8
    fd = np.stack([(m.force(p + d, W) - m.force(p - d, W)) / (2 * h) for d in np.eye(2) * h], -1)
    np.testing.assert_allclose(m.stiffness(p, W), -fd, rtol=1e-5, atol=1e-15)
    # curvature = derivative of the slope (finite difference)
    fd_c = [(m.slope(p + d)[i] - m.slope(p - d)[i]) / (2 * h) for i, d in enumerate(np.eye(2) * h)]
    np.testing.assert_allclose(m.curvature(p), fd_c, rtol=1e-6)


def test_meniscus_is_a_restoring_spring_that_stiffens_toward_the_wall():
    m = Meniscus()
    xs = np.array([[0.0, 0.0], [2e-3, 0.0], [4e-3, 0.0], [4.9e-3, 0.0]])
    k = m.stiffness(xs, W)
    assert k.shape == (4, 2, 2)
    assert np.all(np.diff(k[:, 0, 0]) > 0) and np.all(k[:, 0, 0] > 0)
    np.testing.assert_allclose(m.stiffness(-xs, W), k)  # mirror symmetry


def test_fig15_pid_is_the_linear_part_and_rows_average_the_seeds():
    sc = Fig15Scenario("paper model", meniscus=(True,))
    _, _, rows, runs = fig15(
        speeds=(80e-6,),
        gain_sets=("hand", "hand_normalized"),
        scenarios=(sc,),
        settle_time=1.0,
        n_seeds=2,
    )
    assert len(rows) == 4
    by = {(r.gains, r.controller): r for r in rows}
    # both hand sets share k_p, k_i, k_d: one PID run for both
    assert by["hand", "pid"].sse_um == by["hand_normalized", "pid"].sse_um
    assert runs["paper model/hand/pid/on"].batch == 2
    res = runs["paper model/hand_normalized/anpid/on"]
    sse = res.metrics().sse * 1e6
    assert by["hand_normalized", "anpid"].sse_um[0] == pytest.approx(sse.mean())
    assert by["hand_normalized", "anpid"].sse_sd_um[0] == pytest.approx(sse.std())
    # the adaptation moved the gains; the PID's stayed put
    assert np.ptp(res.gains["kp"]) > 0
    np.testing.assert_array_equal(np.ptp(runs["paper model/hand/pid/on"].gains["kp"], axis=0), 0)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"label": ""}, "label"),
        ({"label": "x", "model": "exact"}, "model"),
        ({"label": "x", "current_levels": -1}, "current_levels"),
        ({"label": "x", "meniscus": ()}, "meniscus"),
        ({"label": "x", "core_factor": 0.0}, "core_factor"),
        ({"label": "x", "noise_std": -1e-6}, "noise_std"),
    ],
)
def test_invalid_scenarios_name_the_parameter(kw, name):
    with pytest.raises(ParameterError, match=name):
        Fig15Scenario(**kw)


def test_fig15_rejects_no_seeds():
    with pytest.raises(ParameterError, match="n_seeds"):
        fig15(n_seeds=0, scenarios=())


# --- Fig 13 from data (experiments.rig_tracking) -----------------------------------------


def _synthetic_run(root, name, speed, tau, *, close=True, noise=0.0, kick=0.0, seed=0, camera=None):
    """A fabricated rig dataset: the planned paper path at ``speed`` followed by an exact
    first-order lag ``tau`` (plus optional noise and a start kick), at 30 frames/s;
    ``camera``, if given, is its ``meta.json`` camera record."""
    from magcarrier.analysis.lag import lag_response
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.rig.run.dataset import Recorder

    scene, path = planned("paper")
    traj = Trajectory.from_path(path, speed=speed)
    t = np.arange(0.0, traj.t[-1] + 3.0, 1 / 30)
    ref, _ = traj.at(t)
    pos = lag_response(t, ref, ref[0], tau)
    rng = np.random.default_rng(seed)
    pos = pos + rng.normal(0, noise, pos.shape)
    pos[:, 0] += kick * np.exp(-t / 0.5) * (1 - np.exp(-t / 0.1))
    meta = {"scene": scene.to_dict(), "reference": {"speed_m_s": speed},
            "controller": {"kind": "PID", "params": {}}}  # fmt: skip
    if camera is not None:
        meta["camera"] = camera
    rec = Recorder(root, name, meta, fsync_period_s=60.0)
    for k in range(len(t)):
        rec.write({"t_s": t[k], "frame_index": k, "dropped_frames": 0, "latency_s": 1e-3,
                   "ref_x_m": ref[k, 0], "ref_y_m": ref[k, 1], "est_x_m": pos[k, 0],
                   "est_y_m": pos[k, 1], "kp_x": 100.0, "kp_y": 100.0})  # fmt: skip
    if close:
        rec.close("reached")
    return rec.path


@pytest.fixture(scope="module")
def synthetic_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("rig")
    slow = [
        _synthetic_run(root, f"slowlag-{v}um", v * 1e-6, 2.0, noise=0.3e-6) for v in (58, 44, 35)
    ]
    fast = [_synthetic_run(root, f"fastlag-{v}um", v * 1e-6, 0.05, noise=0.3e-6) for v in (58, 35)]
    return slow, fast


def test_fig13_fit_gives_back_a_known_lag_and_the_text_follows(synthetic_runs):
    from magcarrier.analysis.lag import lag_ise
    from magcarrier.experiments import rig_tracking as rt
    from magcarrier.reporting.sections import rig_tracking as shown

    slow, fast = synthetic_runs
    res = rt.run(rt.Params(datasets=tuple(slow + fast)))
    by = {r.name.split("-", 1)[1]: r for r in res.runs}
    for r in res.runs:
        want = 2.0 if r.group == "slowlag" else 0.05
        assert r.lag.tau == pytest.approx(want, rel=0.02)
        assert r.lag.explained > 0.9 and r.complete
        assert r.transient == 0.0  # a pure lag has no start transient
        np.testing.assert_allclose(r.ise_after, r.ise)
    # the τ the paper's ISE implies on the lag's own reference: ISE_lag(τ) = paper's ISE
    r58 = by["slowlag-58um"]
    for k in (0, 1):
        tau_k = r58.implied_tau[k]
        ise_k = lag_ise(r58.t, r58.ref, tau_k)[k] * 1e6
        assert ise_k == pytest.approx(rt.paper.FIG13_PAPER_ISE[58e-6][k], rel=1e-4)
    rows, notes = shown.section(res)
    q = {r.quantity: r for r in rows}
    assert q["first-order-lag τ, 58 µm/s, slowlag"].ours == pytest.approx(2.0, rel=0.02)
    assert q["ISE x, 58 µm/s, slowlag"].paper == 0.43
    assert "A first-order lag fits with τ = 2 s" in notes
    assert "A first-order lag fits with τ = 0.05 s" in notes
    # the slow lag is the one inside the range of rates the paper's ISEs imply; nothing
    # is concluded about the paper's loop from that
    assert "The runs 'slowlag' runs at 0.5 /s (τ = 2 s), inside that range" in notes
    assert "The runs 'fastlag' runs at 20 /s (τ = 0.05 s), outside that range" in notes
    assert "most likely" not in notes and "within a factor" not in notes
    assert q["closed-loop rate 1/τ, slowlag"].claim.status == "reproduced"
    assert q["closed-loop rate 1/τ, fastlag"].claim.status == "not reproduced"
    # a synthetic dataset records no simulated rig: it counts as a hardware dataset
    assert q["ISE x, 58 µm/s, slowlag"].claim.evidence == "hardware dataset"
    # the ISE quoted is the data's (rectangle rule on the 30 fps frames), slowest run first
    from magcarrier.rig import load

    tot = []
    for p in slow[::-1]:
        ds = load(p)
        tot.append(float(np.sum((ds.xy("ref") - ds.xy("est")) ** 2)) / 30 * 1e6)
    assert "ISE x + y " + " / ".join(f"{v:.2g}" for v in tot) + " mm²·s: rising" in notes
    # a fixed lag τ lags by v·τ for a time L/v: ISE ≈ v τ² L ∝ v¹, like the paper's rise
    n = np.polyfit(np.log([35, 44, 58]), np.log(tot), 1)[0]
    assert 0.9 < n < 1.3
    assert f"(ISE ∝ v^{n:.2f}" in notes
    pv = sorted(rt.paper.FIG13_PAPER_ISE)
    n_paper = np.polyfit(np.log(pv), np.log([sum(rt.paper.FIG13_PAPER_ISE[v]) for v in pv]), 1)[0]
    trend = q["speed exponent n of ISE x + y ∝ v^n, slowlag"]
    assert trend.ours == pytest.approx(n) and trend.paper == pytest.approx(n_paper)
    # a fixed lag: τ does not depend on the speed, and the lag alone predicts ISE ∝ v¹
    assert "τ ∝ v^0.00, so the lag alone predicts ISE ∝ v^1.00" in notes
    only_fast = rt.run(rt.Params(datasets=tuple(fast)))
    _, notes_fast = shown.section(only_fast)
    assert "outside that range" in notes_fast and "slowlag" not in notes_fast


def test_fig13_marks_incomplete_runs_and_finds_a_start_transient(tmp_path):
    from magcarrier.experiments import rig_tracking as rt
    from magcarrier.reporting.sections import rig_tracking as shown

    killed = _synthetic_run(tmp_path, "cut-58um", 58e-6, 0.05, close=False)
    kicked = _synthetic_run(tmp_path, "kick-44um", 44e-6, 0.05, kick=200e-6)
    broken = _synthetic_run(tmp_path, "broken-35um", 35e-6, 0.05)
    (broken / "meta.json").write_text("[1, 2]")  # not an object: a corrupt dataset
    res = rt.run(rt.Params(datasets=(killed, kicked, broken)))
    a, b = res.runs
    assert [(n, st) for n, st, _ in res.unreadable] == [(broken.name, "corrupt")]
    assert a.state == "killed" and not a.complete
    rows, notes = shown.section(res)
    cut = [r for r in rows if "cut" in r.quantity]
    assert cut and all("[killed]" in r.quantity for r in cut)
    assert "**Incomplete runs**" in notes and a.name in notes
    assert f"{broken.name} (corrupt: not analysed)" in notes
    assert rows[0].quantity == f"run {broken.name} [corrupt]" and rows[0].ours is None
    # the kick (200 µm decaying over 0.5 s) is a start transient of about 2-3 s
    assert 1.0 < b.transient < 4.0 and b.ise_start_share > 0.5
    tables = rt.tables(res)
    assert list(tables["fig13_metrics"]["state"]) == ["killed", "complete"]


def test_fig13_says_when_a_latency_is_a_lockstep_processing_time(tmp_path):
    from magcarrier.experiments import rig_tracking as rt
    from magcarrier.reporting.sections import rig_tracking as shown
    from magcarrier.rig import load
    from magcarrier.rig.run import run_info as ri

    runs = {
        "live": _synthetic_run(tmp_path, "live-58um", 58e-6, 0.05),  # no camera record: live
        "paced": _synthetic_run(
            tmp_path, "paced-44um", 44e-6, 0.05, camera={"kind": "simulated", "realtime": True}
        ),
        "lockstep": _synthetic_run(
            tmp_path, "lock-35um", 35e-6, 0.05, camera={"kind": "replay", "realtime": False}
        ),
    }
    assert {k: ri.paced_in_real_time(load(p)) for k, p in runs.items()} == {
        "live": True, "paced": True, "lockstep": False,
    }  # fmt: skip
    # a replayed camera that did not record "realtime" (older datasets) was not paced
    old = _synthetic_run(tmp_path, "old-35um", 35e-6, 0.05, camera={"kind": "replay"})
    assert ri.paced_in_real_time(load(old)) is False
    assert ri.run_metrics(load(runs["lockstep"]))["paced_in_real_time"] is False
    rows, _ = shown.section(rt.run(rt.Params(datasets=tuple(runs.values()))))
    lat = {r.quantity.split(", ")[-1]: r.note for r in rows if "loop latency" in r.quantity}
    assert set(lat) == {"live", "paced", "lock"}
    assert "not a real-time latency" in lat["lock"]
    assert not any("lockstep" in lat[k] for k in ("live", "paced"))


def test_fig13_errors():
    from magcarrier.experiments import rig_tracking as rt
    from magcarrier.reporting.sections import rig_tracking as shown

    for kw, name in (({"window": 0.0}, "window"), ({"settle_factor": 1.0}, "settle_factor"),
                     ({"smooth_s": -1.0}, "smooth_s"), ({"table_step": 0}, "table_step")):  # fmt: skip
        with pytest.raises(ParameterError, match=name):
            rt.Params(**kw)
    with pytest.raises(ParameterError, match=r"res\.runs"):
        shown.section(rt.Result(rt.Params(), []))


def test_fig13_shipped_runs_and_plot_errors():
    from magcarrier.experiments import rig_tracking as rt
    from magcarrier.plotting.rig_tracking import plot_fig13_gains, plot_fig13_rig_tracking

    paths = rt.shipped_datasets()
    stems = [p.name.split("-", 1)[1].rsplit("-", 1)[0] for p in paths]
    assert sorted(set(stems)) == sorted(rt.SHIPPED_RUNS) and len(paths) == 6
    with pytest.raises(ValueError, match="at least one run"):
        plot_fig13_rig_tracking([])
    with pytest.raises(ValueError, match="at least one run"):
        plot_fig13_gains([])


def test_fig13_says_when_an_adaptive_controller_acts_as_a_fixed_gain_pi():
    """The Fig 13 text calls the A-NPID static only when its gains stay within 5 %."""
    from types import SimpleNamespace

    from magcarrier.reporting.sections.rig_tracking import gain_sentence

    t = np.linspace(0, 1, 50)
    still = SimpleNamespace(controller="ANPID", rms_after=2e-6,
                            gains={"kp": np.c_[1 + 0.01 * t, 1 + 0 * t]})  # fmt: skip
    moving = SimpleNamespace(controller="ANPID", rms_after=2e-6,
                             gains={"kp": np.c_[1 + 0.5 * t, 1 + 0 * t]})  # fmt: skip
    assert "fixed-gain PI" in gain_sentence([still]) and "2 µm RMS" in gain_sentence([still])
    assert "fixed-gain PI" not in gain_sentence([moving]) and "+50 %" in gain_sentence([moving])
