"""The control loop with fake devices, and the coil calibration."""

from __future__ import annotations

import os
import signal
import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.control.controllers import PID
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.rig.run.cameras import SimulatedCamera
from magcarrier.rig.run.dataset import RUN_COLUMNS, Recorder, load
from magcarrier.rig.run.loop import ControlLoop, Estimate, LoopConfig, latency_summary
from magcarrier.validation import ParameterError

# -- coil calibration --------------------------------------------------------------------


def test_calibration_closed_form_at_a_known_point():
    cal = CoilCalibration(
        supply_voltage=12.0, coil_resistance=6.0, driver_drop_v=1.0, driver_drop_ohm=0.5
    )
    # I = 1 A: drop 1.5 V, headroom 10.5 V, duty = 6/10.5
    np.testing.assert_allclose(cal.duties([1.0, 0, 0, 0])[0], 6.0 / 10.5)
    np.testing.assert_allclose(cal.currents([1.0] * 4), (12 - 1) / 6.5)
    np.testing.assert_allclose(cal.max_current, (12 - 1) / 6.5)


@given(
    st.lists(st.floats(0, 2.0), min_size=4, max_size=4),
    st.floats(12, 30),
    st.floats(4, 8),
)
def test_calibration_round_trip(currents, supply, r):
    cal = CoilCalibration(supply_voltage=supply, coil_resistance=r)
    i = np.asarray(currents)
    reach = i <= cal.max_current
    back = cal.currents(cal.duties(i))
    np.testing.assert_allclose(back[reach], i[reach], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(back[~reach], cal.max_current[~reach])


def test_calibration_per_coil_resistance_and_clip():
    cal = CoilCalibration(coil_resistance=(5.0, 6.0, 7.0, 8.0), max_duty=0.8)
    d = cal.duties(np.full((3, 4), 1.0))
    assert d.shape == (3, 4) and np.all(np.diff(d[0]) > 0)  # larger R needs more duty
    assert np.all(cal.duties(np.full(4, 50.0)) == 0.8)
    with pytest.raises(ParameterError, match="max_current"):
        cal.duties(np.full(4, 50.0), clip=False)


@pytest.mark.parametrize(
    ("cls", "kwargs", "name"),
    [
        (CoilCalibration, {"supply_voltage": 0}, "supply_voltage"),
        (CoilCalibration, {"coil_resistance": -6}, "coil_resistance"),
        (CoilCalibration, {"coil_resistance": (6, 6, 6)}, "coil_resistance"),
        (CoilCalibration, {"driver_drop_v": 20}, "driver_drop_v"),
        (CoilCalibration, {"driver_drop_ohm": -1}, "driver_drop_ohm"),
        (CoilCalibration, {"max_duty": 1.5}, "max_duty"),
        (LoopConfig, {"lost_limit_s": 0}, "lost_limit_s"),
        (LoopConfig, {"goal_tolerance": -1}, "goal_tolerance"),
        (LoopConfig, {"max_duration_s": 0}, "max_duration_s"),
    ],
)
def test_calibration_and_loop_config_reject_bad_parameters(cls, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        cls(**kwargs)


def test_calibration_rejects_bad_inputs():
    cal = CoilCalibration()
    with pytest.raises(ParameterError, match="only pull"):
        cal.duties([-0.1, 0, 0, 0])
    with pytest.raises(ParameterError, match=r"\(\.\.\., 4\)"):
        cal.duties([0.1, 0.2])
    with pytest.raises(ParameterError, match=r"in \[0, 1\]"):
        cal.currents([1.2, 0, 0, 0])


# -- the loop with fake devices ----------------------------------------------------------


class FakeLink:
    """Records what the loop sends; can fail after a number of SETs."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.duties = np.zeros(4)
        self.sets = 0
        self.stops = 0
        self.fail_after = fail_after
        self.dead = False

    def set_duties(self, duties):
        if self.dead or (self.fail_after is not None and self.sets >= self.fail_after):
            self.dead = True
            raise OSError("link cut")
        self.duties = np.asarray(duties, float).copy()
        self.sets += 1

    def stop(self):
        if self.dead:
            raise OSError("link cut")
        self.duties = np.zeros(4)
        self.stops += 1


COILS = CoilCalibration()
GAIN = 1e-3  # plant: velocity = GAIN * signed axis current, m/s per A


class IntegratorPlant:
    """dx/dt = GAIN * (I(+x) - I(-x), I(+y) - I(-y)), currents read back from the link's duties."""

    def __init__(self, link: FakeLink, start=(0.0, 0.0)) -> None:
        self.link = link
        self.pos = np.asarray(start, float)

    @property
    def position(self):
        return self.pos.copy()

    def advance(self, dt):
        i = COILS.currents(self.link.duties)
        self.pos = self.pos + GAIN * dt * np.array([i[0] - i[1], i[2] - i[3]])


def _allocator(u, xy):
    """Command = signed axis current, A: the coil on the command's side pulls."""
    i = np.clip(np.abs(u), 0, 2.0)
    return np.array([i[0] * (u[0] > 0), i[0] * (u[0] < 0), i[1] * (u[1] > 0), i[1] * (u[1] < 0)])


def _render(pos, index):
    return np.full((2, 2, 3), 0 if pos is None else 255, np.uint8)


def _build(
    tmp_path,
    *,
    link=None,
    goal=(2e-4, -1e-4),
    duration=1.0,
    config=None,
    camera_kw=None,
    on_status=None,
):
    link = link or FakeLink()
    plant = IntegratorPlant(link)
    cam = SimulatedCamera(plant, _render, fps=50, **(camera_kw or {}))
    goal = np.asarray(goal)

    def detector(image, prediction):
        if image[0, 0, 0] == 0:
            return None
        # pixels = metres * 1e6 (1 µm/px), row axis pointing -y
        p = plant.position
        return SimpleNamespace(x=p[0] * 1e6, y=-p[1] * 1e6, radius=8.0, quality=1.0)

    last = {"p": np.zeros(2)}

    def tracker(t, xy):
        if xy is not None:
            last["p"] = np.asarray(xy)
        return Estimate(last["p"].copy(), np.zeros(2), lost=xy is None)

    def reference(t):
        s = min(max(t / duration, 0.0), 1.0)
        return goal * s, goal / duration * (0 < t < duration)

    rec = Recorder(tmp_path, "loop", {"test": True})
    loop = ControlLoop(
        camera=cam,
        link=link,
        detector=detector,
        to_world=lambda px: np.array([px[0], -px[1]]) * 1e-6,
        to_pixels=lambda xy: np.array([xy[0], -xy[1]]) * 1e6,
        tracker=tracker,
        reference=reference,
        reference_duration=duration,
        goal=goal,
        controller=PID(kp=2e4, ki=2e4, u_min=-2, u_max=2),
        allocator=_allocator,
        coils=COILS,
        config=config or LoopConfig(goal_tolerance=5e-6, settle_s=0.2, timeout_after_end_s=3.0),
        recorder=rec,
        on_status=on_status,
    )
    return loop, link, plant, cam


def test_loop_reaches_the_goal_and_records_every_column(tmp_path):
    loop, link, plant, _ = _build(tmp_path)
    res = loop.run()
    assert res.outcome == "reached", res
    assert np.hypot(*(plant.position - loop.goal)) <= 5e-6
    assert link.stops >= 1 and np.all(link.duties == 0)  # coils off at the end
    ds = load(res.path)
    assert ds.outcome == "reached" and ds.n_rows == res.frames == link.sets
    assert set(ds.columns) == {c.name for c in RUN_COLUMNS}
    assert ds.meta["coils_off"] == "host"
    np.testing.assert_allclose(ds["err_x_m"], ds["ref_x_m"] - ds["est_x_m"], atol=1e-12)
    # the recorded currents and duties agree with the calibration, and only pulling coils
    i = np.column_stack([ds[f"i_{k}_A"] for k in ("px", "mx", "py", "my")])
    d = np.column_stack([ds[f"duty_{k}"] for k in ("px", "mx", "py", "my")])
    np.testing.assert_allclose(COILS.duties(i), d, rtol=1e-7, atol=1e-9)
    assert not np.any((i[:, 0] > 0) & (i[:, 1] > 0)) and not np.any((i[:, 2] > 0) & (i[:, 3] > 0))
    np.testing.assert_allclose(ds["t_s"], ds["frame_index"] / 50, atol=1e-9)
    assert np.isnan(ds["period_s"][0]) and np.all(ds["latency_s"] > 0)
    np.testing.assert_allclose(
        ds.meta["summary"]["latency_p99_s"], np.percentile(ds["latency_s"], 99), rtol=1e-6
    )


def test_link_cut_mid_run_aborts_keeping_rows(tmp_path):
    loop, _link, _, _ = _build(tmp_path, link=FakeLink(fail_after=20))
    res = loop.run()
    assert res.outcome == "aborted" and "link cut" in res.error
    assert isinstance(res.exception, OSError)
    ds = load(res.path)
    assert ds.outcome == "aborted" and ds.n_rows == 20
    assert ds.meta["coils_off"] == "firmware watchdog"
    with pytest.raises(OSError, match="link cut"):
        _build(tmp_path, link=FakeLink(fail_after=3))[0].run(raise_errors=True)


def test_dropped_frames_are_counted_and_coasted(tmp_path):
    loop, _link, _plant, _cam = _build(tmp_path, camera_kw={"drop": lambda i: 10 <= i < 15})
    res = loop.run()
    assert res.outcome == "reached"
    ds = load(res.path)
    gaps = np.diff(ds["frame_index"])
    assert gaps.max() == 6 and ds["dropped_frames"][-1] == 5 == res.summary["dropped_frames"]


def test_particle_lost_too_long_switches_coils_off(tmp_path):
    cfg = LoopConfig(lost_limit_s=0.3, goal_tolerance=5e-6)
    loop, link, _, _ = _build(tmp_path, config=cfg, camera_kw={"hide": lambda i: i >= 10})
    res = loop.run()
    assert res.outcome == "lost"
    ds = load(res.path)
    assert np.all(ds["found"][:10] == 1) and np.all(ds["found"][10:] == 0)
    # coasted (coils on) for up to 0.3 s, then off
    t_lost = ds["t_s"][9]
    assert ds["t_s"][-1] - t_lost == pytest.approx(0.3 + 0.02, abs=0.021)
    assert ds["duty_px"][-1] == 0 and np.all(link.duties == 0)


def test_short_hide_is_coasted_through(tmp_path):
    loop, *_ = _build(tmp_path, camera_kw={"hide": lambda i: 10 <= i < 20})
    res = loop.run()
    ds = load(res.path)
    assert res.outcome == "reached" and ds["lost"][12] == 1 and ds["found"][12] == 0


def test_timeout_when_the_goal_cannot_be_held(tmp_path):
    cfg = LoopConfig(goal_tolerance=1e-12, settle_s=0.1, timeout_after_end_s=0.5)
    loop, link, *_ = _build(tmp_path, config=cfg)
    res = loop.run()
    assert res.outcome == "timeout" and link.stops >= 1
    cfg = LoopConfig(max_duration_s=0.2)
    res = _build(tmp_path, config=cfg)[0].run()
    assert res.outcome == "timeout" and res.frames == 11


def test_camera_end(tmp_path):
    loop, link, *_ = _build(tmp_path, camera_kw={"duration_s": 0.1})
    res = loop.run()
    assert res.outcome == "camera_ended" and res.frames == 6 and np.all(link.duties == 0)


def test_ctrl_c_and_sigterm_switch_coils_off(tmp_path):
    def interrupt(row):
        if row["frame_index"] == 5:
            raise KeyboardInterrupt

    loop, link, *_ = _build(tmp_path, on_status=interrupt)
    res = loop.run()
    assert res.outcome == "interrupted" and res.frames == 6 and np.all(link.duties == 0)
    assert load(res.path).outcome == "interrupted"

    def terminate(row):
        if row["frame_index"] == 5:
            os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    loop, link, *_ = _build(tmp_path, on_status=terminate)
    res = loop.run()
    assert res.outcome == "terminated" and np.all(link.duties == 0) and link.stops == 1
    assert signal.getsignal(signal.SIGTERM) is before  # handler restored


def test_exception_in_the_detector_aborts_with_coils_off(tmp_path):
    loop, link, *_ = _build(tmp_path)

    def broken(image, prediction):
        raise ValueError("bad frame")

    loop.detector = broken
    res = loop.run()
    assert res.outcome == "aborted" and "bad frame" in res.error and link.stops == 1


def test_latency_summary_matches_numpy():
    rng = np.random.default_rng(1)
    lat = rng.exponential(1e-3, 500)
    per = np.r_[np.nan, rng.normal(1 / 30, 1e-3, 499)]
    s = latency_summary(lat, per)
    assert s["latency_p50_s"] == pytest.approx(np.median(lat))
    assert s["latency_p99_s"] == pytest.approx(np.percentile(lat, 99))
    assert s["jitter_s"] == pytest.approx(np.std(per[1:]))
    assert latency_summary(np.array([]), np.array([]))["latency_p50_s"] is None


# -- metrics of a recorded run -------------------------------------------------------------


def test_run_metrics_closed_form(tmp_path):
    from magcarrier.planning.scene import Scene
    from magcarrier.rig.run.run_info import run_metrics

    scene = Scene.load("data/scenes/paper.toml")
    n, d = 90, 10e-6
    rec = Recorder(tmp_path, "m", {"scene": scene.to_dict()})
    for k in range(n):
        g = scene.goal
        rec.write(
            {"t_s": k / 30, "frame_index": k, "dropped_frames": 0, "latency_s": 1e-3 * (1 + k % 3),
             "ref_x_m": g[0], "ref_y_m": g[1], "est_x_m": g[0] + d, "est_y_m": g[1],
             "truth_x_m": g[0] + 2 * d, "truth_y_m": g[1]}
        )  # fmt: skip
    rec.close("reached")
    m = run_metrics(load(rec.path))
    assert m["ise_x_mm2s"] == pytest.approx(d**2 * n / 30 * 1e6)
    assert m["ise_y_mm2s"] == 0
    assert m["ise_x_mm2s_truth"] == pytest.approx(4 * d**2 * n / 30 * 1e6)
    assert m["sse_um"] == pytest.approx(10.0) and m["max_dev_um"] == pytest.approx(10.0)
    assert m["collided"] is False and m["latency_p50_ms"] == pytest.approx(2.0)
    assert m["outcome"] == "reached" and m["frames"] == n
    assert m["ise_start_share"] == pytest.approx(1.0)  # 90 frames < 3 s: all in the start window
    assert np.isnan(m["rms_error_um_after_start"])
    m1 = run_metrics(load(rec.path), start_s=1.0)
    assert m1["ise_start_share"] == pytest.approx(30 / 90)
    assert m1["rms_error_um_after_start"] == pytest.approx(10.0)
    # a path through an obstacle collides
    rec = Recorder(tmp_path, "c", {"scene": scene.to_dict()})
    c = scene.obstacles[0].center
    for k in range(3):
        rec.write(
            {"t_s": k / 30, "ref_x_m": c[0], "ref_y_m": c[1], "est_x_m": c[0], "est_y_m": c[1]}
        )
    rec.close()
    assert run_metrics(load(rec.path))["collided"] is True
    rec = Recorder(tmp_path, "short")
    rec.write({"t_s": 0.0})
    rec.close()
    with pytest.raises(ValueError, match="too few"):
        run_metrics(load(rec.path))


# -- the simulated plant --------------------------------------------------------------------


def test_sim_plant_drift_matches_stokes_and_stops_at_the_wall():
    from magcarrier.control.disturbances import Disturbances, Meniscus, apparent_weight
    from magcarrier.control.simulator import System
    from magcarrier.rig.boards.simulated_rig import SimPlant, sim_coils

    system = System.build("full", "paper")
    coils = sim_coils()
    duties = np.zeros(4)
    start = np.array([-1.3e-3, -0.9e-3])
    men = Meniscus()
    plant = SimPlant(
        system, start, lambda: duties, coils, disturbances=Disturbances(meniscus=men), substeps=8
    )
    plant.advance(1e-3)  # 1 ms: the meniscus force barely changes over the displacement
    f = men.force(start, apparent_weight(system.particle))
    v = f / system.plant.drag  # terminal velocity; from rest: x(t) = v (t - T (1 - e^{-t/T}))
    tau = system.plant.mass / system.plant.drag
    expected = v * (1e-3 - tau * (1 - np.exp(-1e-3 / tau)))
    np.testing.assert_allclose(plant.position - start, expected, rtol=1e-3)
    assert np.all(np.sign(plant.position - start) == np.sign(f))
    # no force at all: the particle stays
    still = SimPlant(system, np.zeros(2), lambda: duties, coils)
    still.advance(0.1)
    np.testing.assert_allclose(still.position, 0.0, atol=1e-15)
    # full current on the +x coil: pulled to the wall, stopped a radius inside it
    duties_on = np.array([0.8, 0, 0, 0])
    run = SimPlant(system, np.zeros(2), lambda: duties_on, coils)
    for _ in range(30):
        run.advance(1 / 30)
    assert run.position[0] == pytest.approx(5e-3 - system.particle.radius)
    assert run.velocity[0] == 0.0
    with pytest.raises(ParameterError, match="dt"):
        run.advance(0.0)
    for kwargs, name in (
        ({"start": (0.0, 0.0, 0.0)}, "start"),
        ({"start": (np.nan, 0.0)}, "start"),
        ({"half_width": system.particle.radius}, "half_width"),
        ({"substeps": 0}, "substeps"),
    ):
        args = {"start": np.zeros(2)} | kwargs
        with pytest.raises(ParameterError, match=name):
            SimPlant(system, args.pop("start"), lambda: duties, coils, **args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"goal": (np.nan, 0.0)}, "goal"),
        ({"goal": (1e-4, 0.0, 0.0)}, "goal"),
        ({"duration": -1.0}, "reference_duration"),
    ],
)
def test_loop_rejects_a_bad_goal_or_reference_duration(tmp_path, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        _build(tmp_path, **kwargs)


def test_divergence_switches_coils_off(tmp_path):
    loop, link, _, _ = _build(tmp_path, duration=5.0)
    loop.allocator = lambda u, xy: _allocator(-np.asarray(u), xy)  # a wired-backwards coil pair
    res = loop.run()
    assert res.outcome == "diverged" and np.all(link.duties == 0)
    ds = load(res.path)
    err = np.hypot(ds["err_x_m"], ds["err_y_m"])
    assert err[-1] > 500e-6 and np.all(err[:-1] <= 500e-6)
    assert ds["duty_px"][-1] == ds["duty_mx"][-1] == 0


# -- the force-driven tracker ----------------------------------------------------------------


def _rig_like_system():
    from magcarrier.control.simulator import System, physical_core_factor
    from magcarrier.rig.boards.simulated_rig import RIG_MISMATCH

    return System.build("full", "paper", core_factor=physical_core_factor(), mismatch=RIG_MISMATCH)


def _track_steps(adapter, system, *, outlier_at=None, offset=30e-6, frames=120, seed=0):
    """Feed ``adapter`` noisy detections of a SimPlant whose coil currents jump every 20 frames.

    The currents switch between coils (0.2-0.4 A: the particle's speed jumps by up to
    ~0.4 mm/s within a frame, its time constant m/c being < 1 ms); the loop's part is
    played here: after each frame the adapter is told the currents sent.
    """
    from magcarrier.rig.boards.simulated_rig import SimPlant, sim_coils

    coils = sim_coils()
    pattern = np.array(
        [[0.3, 0, 0, 0], [0, 0, 0.4, 0], [0, 0.2, 0, 0], [0, 0, 0, 0.35], [0, 0, 0, 0], [0.4, 0, 0.3, 0]]
    )  # fmt: skip
    rng = np.random.default_rng(seed)
    currents = np.zeros(4)
    plant = SimPlant(system, np.zeros(2), lambda: coils.duties(currents), coils)
    err, accepted = [], []
    for k in range(frames):
        if k:
            plant.advance(1 / 30)
        z = plant.position + rng.normal(0, 0.3e-6, 2)
        if k == outlier_at:
            z = z + np.array([offset, 0.0])
        before = adapter.rejected
        est = adapter(k / 30, z)
        accepted.append(adapter.rejected == before)
        err.append(np.hypot(*(est.position - plant.position)))
        currents = pattern[(k // 20) % len(pattern)]
        adapter.commanded(coils.currents(coils.duties(currents)), est.position)
    return np.array(err), np.array(accepted)


def test_force_driven_tracker_follows_the_real_motion_and_rejects_an_outlier():
    from magcarrier.rig.run.session import TrackerAdapter, rig_tracker, rig_tracker_params
    from magcarrier.vision.tracker import Tracker

    system = _rig_like_system()
    err, ok = _track_steps(rig_tracker(system), system)
    assert ok.all()  # every real detection accepted, through every current jump
    assert np.max(err[3:]) < 3e-6  # the track stays on the particle (µm)
    # the same filter without the force drive gates the real velocity jumps out
    undriven = TrackerAdapter(Tracker(rig_tracker_params(), keep_history=False))
    assert not undriven.driven
    _, ok_cv = _track_steps(undriven, system)
    assert not ok_cv.all()
    # a detection 30 µm off (debris, a false detection) is still rejected, the track holds
    err, ok = _track_steps(rig_tracker(system), system, outlier_at=50)
    assert not ok[50] and ok[:50].all() and ok[51:].all()
    assert err[50] < 5e-6 and np.max(err[3:]) < 3e-6


def test_tracker_adapter_delays_the_commanded_force():
    from magcarrier.rig.run.session import TrackerAdapter, model_force, rig_tracker_params
    from magcarrier.vision.tracker import Tracker

    system = _rig_like_system()
    adapter = TrackerAdapter(Tracker(rig_tracker_params()), model_force(system), delay_frames=1)
    assert adapter.driven and np.all(adapter.pending_force() == 0)
    i1, i2, xy = np.array([0.3, 0, 0, 0]), np.array([0, 0, 0.3, 0]), np.array([1e-4, -2e-4])
    adapter.commanded(i1, xy)
    assert np.all(adapter.pending_force() == 0)  # one frame of latency: not seen yet
    adapter.commanded(i2, xy)
    np.testing.assert_allclose(adapter.pending_force(), model_force(system)(i1, xy))
    adapter.commanded(i2, np.full(2, np.nan))  # no estimate yet: nothing commanded
    adapter.commanded(np.zeros(4), xy)
    assert np.all(adapter.pending_force() == 0)
    info = adapter.info()
    assert info["force_driven"] and info["delay_frames"] == 1
    assert info["params"]["drag_coefficient"] == pytest.approx(system.particle.drag_coefficient)
    with pytest.raises(ParameterError, match="delay_frames"):
        TrackerAdapter(delay_frames=-1)


def test_model_force_is_the_controllers_model():
    from magcarrier.control.simulator import System
    from magcarrier.paper import b_constant
    from magcarrier.rig.run.session import model_force

    xy = np.array([[3e-4, -1e-3]])
    cur = np.array([0.2, 0.0, 0.0, 0.5])
    full = _rig_like_system()
    f = model_force(full)(cur, xy[0])
    np.testing.assert_allclose(f, full.actuation.force(xy, cur, full.model_particle)[0])
    # the truth differs by the mismatch: 0.9² from the core factor times the χm factor
    true = full.plant.force(xy, cur)[0]
    a0, a1 = full.model_particle.magnetic_coefficient, full.particle.magnetic_coefficient
    np.testing.assert_allclose(true, f * 0.9**2 * a1 / a0, rtol=1e-9)
    paper = System.build("paper")
    a, b = paper.model_particle.magnetic_coefficient, b_constant("paper")
    expect = a * b * np.array([0.2 - 0.0, 0.0 - 0.5])  # Eq 27: a·b·(I₊ - I₋) per axis
    np.testing.assert_allclose(model_force(paper)(cur, xy[0]), expect)


def test_rig_tracker_params_from_physics_and_the_detectors_noise():
    from magcarrier.physics.particle import Particle
    from magcarrier.rig.run.session import DETECTOR_RMS_PX, rig_tracker_params
    from magcarrier.vision.accuracy import detection_errors

    p = rig_tracker_params(fps=25.0, pixel_size=5e-6)
    assert p.accel_std == pytest.approx(0.3 * 2e-4 * 25.0)
    assert p.measurement_std == pytest.approx(DETECTOR_RMS_PX / np.sqrt(2) * 5e-6)
    assert p.drag_coefficient == pytest.approx(6 * np.pi * 1.0e-3 * Particle().radius, rel=0.02)
    # the constant covers the detector's measured error on the simulated rig's frames
    assert detection_errors(n=40, seed=5).rms_px <= DETECTOR_RMS_PX
    with pytest.raises(ParameterError, match="fps"):
        rig_tracker_params(fps=0)


def test_simulated_rig_defaults_are_the_physical_rig():
    import tomllib

    from magcarrier.control.simulator import physical_core_factor
    from magcarrier.rig.boards.simulated_rig import sim_coils

    with open("rig/protocol/protocol.toml", "rb") as f:
        spec = tomllib.load(f)
    volts = [
        t["supply_voltage_v"]
        for t in spec.values()
        if isinstance(t, dict) and "supply_voltage_v" in t
    ]
    assert volts == [15.0] and sim_coils().supply_voltage == volts[0]
    assert 5.0 < physical_core_factor() < 6.5


# -- STATUS polls off the control thread ---------------------------------------------------


class BlockingStatusLink(FakeLink):
    """A link whose STATUS reply never comes while ``release`` is unset (a hung poll)."""

    def __init__(self) -> None:
        super().__init__()
        import threading

        self.release = threading.Event()
        self.polls = 0
        self.threads: set[str] = set()

    def status(self):
        import threading

        self.polls += 1
        self.threads.add(threading.current_thread().name)
        if self.polls > 1:  # the first (before the run) answers; the next ones hang
            self.release.wait(30)
        return SimpleNamespace(uptime_s=float(self.polls), watchdog_trips=0, bad_frames=0,
                               flags=0, reset_cause=1, watchdog_timeout_s=0.2)  # fmt: skip


def test_a_hung_status_poll_never_holds_the_control_thread(tmp_path):
    import threading

    link = BlockingStatusLink()
    link.timeout = 0.05  # the loop waits this (+0.5 s) for the poll in flight at the end
    cfg = LoopConfig(goal_tolerance=5e-6, settle_s=0.2, timeout_after_end_s=3.0,
                     status_period_s=1e-3)  # fmt: skip
    res = _build(tmp_path, link=link, config=cfg)[0].run()
    link.release.set()
    # on the control thread the second poll would have blocked the run for 30 s
    assert res.outcome == "reached" and res.frames > 30
    assert link.polls == 2 and res.summary["status_polls"] == 0  # no final poll after a hung one
    assert link.threads == {threading.current_thread().name, "status-poll"}


def test_status_poller_hands_back_answers_and_errors_one_at_a_time():
    import threading

    from magcarrier.rig.run.loop import StatusPoller

    gate, started, calls = threading.Event(), threading.Semaphore(0), []

    def poll():
        calls.append(1)
        started.release()
        gate.wait(5)
        if len(calls) == 2:
            raise OSError("no reply")
        return len(calls)

    p = StatusPoller(poll)
    assert p.take() is None and p.request()
    assert not p.request()  # one in flight: not started again
    assert started.acquire(timeout=5) and p.in_flight and p.take() is None
    gate.set()
    assert p.close(5) == (1, None) and len(calls) == 1  # close waits for the poll in flight
    p2 = StatusPoller(poll)
    assert p2.request() and started.acquire(timeout=5)
    answer = p2.close(5)
    assert answer[0] is None and isinstance(answer[1], OSError)
    assert not p2.request()  # closed


def test_status_answers_are_recorded_at_a_later_frame(tmp_path):
    from tests.test_loop_fault_events import StatusLink

    link = StatusLink(trip_at=(10,))
    cfg = LoopConfig(goal_tolerance=5e-6, settle_s=0.2, timeout_after_end_s=3.0,
                     status_period_s=1e-3)  # fmt: skip
    res = _build(tmp_path, link=link, config=cfg)[0].run()
    ds = load(res.path)
    (trip,) = [e for e in ds.events if e["kind"] == "watchdog_trip"]
    assert trip["frame_index"] >= 9  # SET 10 is frame 9's: its poll answers later
    assert res.summary["status_polls"] == link.polls - 1 >= 3  # all but the one before the run


def test_the_detector_is_warmed_up_before_the_first_frame(tmp_path):
    loop, *_, cam = _build(tmp_path)
    order = []
    read, detect = cam.read, loop.detector

    def reading(*a, **k):
        order.append("read")
        return read(*a, **k)

    def detector(image, prediction):
        return detect(image, prediction)

    detector.warm_up = lambda: order.append("warm_up")
    cam.read, loop.detector = reading, detector
    assert loop.run().outcome == "reached"
    assert order[:2] == ["warm_up", "read"] and order.count("warm_up") == 1


def test_cpu_per_frame_up_to_the_set_is_part_of_the_whole_frames(tmp_path):
    import time

    def busy(row):  # 2 ms of CPU after the SET, in on_status
        t = time.thread_time()
        while time.thread_time() - t < 2e-3:
            pass

    res = _build(tmp_path, on_status=busy)[0].run()
    cpu = load(res.path)["cpu_s"]
    s = res.summary
    assert s["cpu_frame_p50_s"] >= 2e-3 + np.median(cpu) * 0.5
    assert s["cpu_frame_p99_s"] >= s["cpu_frame_p50_s"] > 0
    assert s["cpu_p99_s"] == pytest.approx(np.percentile(cpu, 99))


class LockingStatusLink(FakeLink):
    """A link with one lock, as :class:`magcarrier.rig.link.link.FirmwareLink`: SET, STOP and
    STATUS each hold it for the whole exchange; a STATUS reply takes ``reply_s``.

    ``stop`` notes, before taking the lock, whether a poll was running (holding the lock
    or about to) and whether a thread that polled is still alive."""

    def __init__(self, reply_s: float = 0.02) -> None:
        super().__init__()
        import threading

        self.lock = threading.Lock()
        self.reply_s, self.timeout = reply_s, 0.5
        self.in_status, self.polls = False, 0
        self.poll_threads: set = set()
        self.ops: list[str] = []
        self.at_stop: list[tuple[bool, bool]] = []

    def set_duties(self, duties):
        with self.lock:
            self.ops.append("SET")
            super().set_duties(duties)

    def stop(self):
        import threading

        polling = [t for t in self.poll_threads if t is not threading.current_thread()]
        self.at_stop.append((self.in_status, any(t.is_alive() for t in polling)))
        with self.lock:
            self.ops.append("STOP")
            super().stop()

    def status(self, *, retries=None):
        import threading
        import time

        self.poll_threads.add(threading.current_thread())
        with self.lock:
            self.in_status = True
            self.ops.append("STATUS")
            self.polls += 1
            time.sleep(self.reply_s)  # the reply on the wire
            self.in_status = False
            return SimpleNamespace(uptime_s=float(self.polls), watchdog_trips=0, bad_frames=0,
                                   flags=0, reset_cause=1, watchdog_timeout_s=0.2)  # fmt: skip


@pytest.mark.parametrize("ending", ["reached", "interrupted", "aborted"])
def test_stop_never_queues_behind_a_status_poll(tmp_path, monkeypatch, ending):
    """Polls every frame (each 20 ms on the link's lock, frames lockstep): at STOP no poll
    runs and the poller's thread has ended, however the run ends; the frame that ended the
    run asked for no poll; one last poll comes after STOP."""
    from magcarrier.rig.run import loop as loop_module

    asked: list[int] = []  # rows recorded when each poll was asked for

    class Poller(loop_module.StatusPoller):
        def request(self):
            started = super().request()
            if started:
                asked.append(len(rows))
            return started

    monkeypatch.setattr(loop_module, "StatusPoller", Poller)
    rows: list[int] = []

    def on_status(row):
        rows.append(row["frame_index"])
        if len(rows) == 20:  # lockstep frames are fast: let the poller's thread get a core
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not any(
                t.name == "status-poll" for t in set(link.poll_threads)
            ):
                time.sleep(0.001)
        if ending == "interrupted" and len(rows) == 30:
            raise KeyboardInterrupt  # as the live view's Stop button does

    link = LockingStatusLink()
    cfg = LoopConfig(goal_tolerance=5e-6, settle_s=0.2, timeout_after_end_s=3.0,
                     status_period_s=1e-3)  # fmt: skip
    loop = _build(tmp_path, link=link, config=cfg, on_status=on_status)[0]
    if ending == "aborted":  # the detector fails after 30 rows, a poll possibly in flight
        detect = loop.detector

        def detector(image, prediction):
            if len(rows) == 30:
                raise ValueError("bad frame")
            return detect(image, prediction)

        loop.detector = detector
    res = loop.run()
    assert res.outcome == ending and link.stops == 1
    assert link.at_stop == [(False, False)]  # no poll running, the poller's thread ended
    assert asked and any(t.name == "status-poll" for t in link.poll_threads)  # it polled
    if ending != "aborted":  # the frame that ended the run asked for no poll
        assert max(asked) < len(rows)
    last = len(link.ops) - 1 - link.ops[::-1].index("STOP")
    assert link.ops[last + 1 :] == ["STATUS"]  # the one last poll, after STOP
    ds = load(res.path)
    assert ds.meta["coils_off"] == "host" and ds.n_rows == len(rows)
    assert res.summary["status_polls"] == link.polls - 1  # all but the one before the run


def test_closing_the_poller_never_leaves_a_poll_half_started():
    """``close`` right after ``request``: either the poll ran and its answer is returned,
    or it never started; in both cases nothing is in flight afterwards."""
    from magcarrier.rig.run.loop import StatusPoller

    seen = {"ran": 0, "skipped": 0}
    for _ in range(40):
        calls: list[int] = []
        p = StatusPoller(lambda calls=calls: calls.append(1) or len(calls))
        assert p.request()
        answer = p.close(5)
        assert not p.in_flight and not p.request()
        assert (answer == (1, None)) if calls else (answer is None)
        seen["ran" if calls else "skipped"] += 1
    assert sum(seen.values()) == 40


def test_ctrl_c_while_waiting_for_a_poll_at_the_end_still_sends_stop(tmp_path, monkeypatch):
    from magcarrier.rig.run import loop as loop_module

    def impatient(self, timeout_s=1.0):
        raise KeyboardInterrupt  # pressed again while the poll in flight is waited for

    monkeypatch.setattr(loop_module.StatusPoller, "close", impatient)
    link = LockingStatusLink(reply_s=0.0)
    res = _build(tmp_path, link=link)[0].run()
    assert res.outcome == "reached" and link.stops == 1 and np.all(link.duties == 0)
    assert link.ops[-1] == "STOP"  # no last poll after a wait cut short
    assert load(res.path).meta["coils_off"] == "host"
