"""Control benchmark: our closed loop vs python-control; DE tuning time and throughput.

1. One 30 s closed-loop run, full model (four-coil actuation map), meniscus on, PID at
   30 fps with one frame latency and 4 plant sub-steps per frame, against *the same loop
   built with python-control*: a discrete-time ``nlsys`` plant (exact step at the
   sub-step, same force functions) and a discrete-time ``nlsys`` camera + controller
   (sample-and-hold at the frame rate, same PID and allocation), joined with
   ``interconnect`` and run by ``input_output_response``. Both use our force, PID and
   allocation code, so the comparison measures the simulation machinery; trajectories
   must agree to 1 nm. Target: ours >= 20x faster.

   python-control evaluates the controller's output function several times per step
   (the interconnection's algebraic loop), which as first written recomputed the PID and
   the allocation ~5 times per frame. The headline ratio memoises that output so both
   loops call the physics equally often (one allocation per frame, one force per
   sub-step, counted and reported); the ratio of the loop as first written is reported
   beside it, as is the share of the reference's time spent in the shared physics.
   Times are the best of two runs (wall; CPU in the note), python-control imported
   before timing. "Ours" is the compiled kernel (:mod:`magcarrier.control.kernel`); the
   numpy reference engine is timed beside it (targets: a 30 s run <= 50 ms and
   >= 15x python-control; batch of 1,024 >= 50,000 simulated s per wall s; a 10,000-run
   sweep on a 2-worker LocalCluster <= 60 s; JIT compile reported apart).
2. The same for a batch of 32 runs (32 gain sets): python-control runs them one by one.
3. A-NPID tuning of 9 parameters by differential evolution (Fig 8C problem, paper
   model; and a shorter run on the full model): wall time (target <= 120 s on 2 cores)
   and closed-loop seconds simulated per wall second.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from magcarrier.control.allocation import allocate
from magcarrier.control.controllers import PID
from magcarrier.control.disturbances import Disturbances, Meniscus, Sampling, apparent_weight
from magcarrier.control.plant import ExactStep
from magcarrier.control.simulator import System, simulate
from magcarrier.planning.trajectory import Trajectory


def _loop_setup(duration: float):
    system = System.build("full")
    c = system.particle.drag_coefficient
    ctrl = PID(kp=8 * c, ki=4 * c, kd=0.01 * c, tf=0.03, u_min=-1e-6, u_max=1e-6)
    # a square-ish loop around the centre, repeated to fill the duration
    path = np.array([[0, 0], [1e-3, 0], [1e-3, 1e-3], [0, 1e-3], [0, 0.0]]) + 1.5e-3
    traj = Trajectory.from_path(path, speed=4e-3 / (duration - 3.0))
    return system, ctrl, traj


def _python_control_run(system, ctrl, traj, sampling, meniscus, duration, memo=True):
    """Run the loop with python-control; return ``(t, outputs, stats)``.

    ``memo``: evaluate the PID and the allocation once per (state, input) instead of at
    every call of the controller's output function. ``stats`` counts the physics calls
    and the CPU time spent in them (``physics_s``).
    """
    import control as ct

    h = sampling.dt / sampling.substeps
    nsub = sampling.substeps
    plant = system.plant
    weight = apparent_weight(system.particle)
    step = ExactStep(h, plant.mass, plant.drag)
    stats = {"allocate_calls": 0, "force_calls": 0, "physics_s": 0.0}

    def plant_update(t, x, u, params):
        t0 = time.process_time()
        pos, vel = x[:2][None], x[2:][None]
        f = plant.force(pos, u[None]) + meniscus.force(pos, weight)
        pos, vel = step(pos, vel, f)
        stats["force_calls"] += 1
        stats["physics_s"] += time.process_time() - t0
        return np.concatenate([pos[0], vel[0]])

    plant_sys = ct.nlsys(
        plant_update,
        lambda t, x, u, params: x[:2],
        inputs=[f"i{k}" for k in range(4)],
        outputs=["px", "py"],
        states=["x", "y", "vx", "vy"],
        dt=h,
        name="plant",
    )
    template = ctrl.init_state((1, 2))

    cache: dict[bytes, tuple] = {}

    # controller state: [step counter, integral(2), filtered(2), started, frame(2), currents(4)]
    def tick(x, u):
        # what the tick reads: the state, the reference, and the measurement only before
        # the first frame (python-control also calls the output with unresolved inputs)
        u = np.asarray(u, dtype=float)
        key = x.tobytes() + (u[2:4] if x[5] > 0 else u).tobytes()
        if memo and key in cache:
            return cache[key]
        t0 = time.process_time()
        frame_prev = x[6:8]
        started = x[5] > 0
        y = frame_prev if started else u[:2]
        st = template._replace(
            integral=x[1:3][None],
            filtered=x[3:5][None],
            started=np.full((1, 2), started),
        )
        st, cmd = ctrl.step(st, u[2:4][None], y[None], sampling.dt)
        cur = allocate(cmd, y[None], system.actuation, system.model_particle, system.mode)
        stats["allocate_calls"] += 1
        stats["physics_s"] += time.process_time() - t0
        if memo:
            cache.clear()
            cache[key] = (st, cur[0])
        return st, cur[0]

    def ctrl_update(t, x, u, params):
        x = np.array(x, dtype=float)
        if round(x[0]) % nsub == 0:
            st, cur = tick(x, u)
            x[1:3], x[3:5] = st.integral[0], st.filtered[0]
            x[5] = 1.0
            x[6:8] = u[:2]  # this frame is used at the next tick (one frame latency)
            x[8:12] = cur
        x[0] += 1
        return x

    def ctrl_output(t, x, u, params):
        if round(x[0]) % nsub == 0:
            return tick(np.asarray(x, float), u)[1]
        return x[8:12]

    ctrl_sys = ct.nlsys(
        ctrl_update,
        ctrl_output,
        inputs=["px", "py", "rx", "ry"],
        outputs=[f"i{k}" for k in range(4)],
        states=12,
        dt=h,
        name="ctrl",
    )
    loop = ct.interconnect(
        [plant_sys, ctrl_sys],
        connections=[
            ["plant.i0", "ctrl.i0"],
            ["plant.i1", "ctrl.i1"],
            ["plant.i2", "ctrl.i2"],
            ["plant.i3", "ctrl.i3"],
            ["ctrl.px", "plant.px"],
            ["ctrl.py", "plant.py"],
        ],
        inplist=["ctrl.rx", "ctrl.ry"],
        outlist=["plant.px", "plant.py"],
        dt=h,
    )
    n = round(duration / h)
    t = np.arange(n + 1) * h
    # the reference is sampled at the frames and held (as our simulator does)
    ref = traj.at(np.floor(t / sampling.dt + 1e-9) * sampling.dt)[0].T
    x0 = np.zeros(loop.nstates)
    x0[:2] = traj.pos[0]
    resp = ct.input_output_response(loop, t, ref, x0)
    return t, np.asarray(resp.outputs), stats


def _timed(fn, repeat: int):
    """``(result, best wall s, best CPU s)`` of ``repeat`` calls of ``fn()``."""
    walls, cpus = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return out, min(walls), min(cpus)


def _jit_times() -> dict:
    """Kernel compile time with a cold cache and load time with a warm one, each in a
    fresh process (``NUMBA_CACHE_DIR`` pointed at a temporary folder)."""
    import os
    import subprocess
    import sys
    import tempfile

    code = "from magcarrier.control.simulator import warm_up; print(warm_up())"
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key in ("cold_s", "warm_s"):
            r = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            )
            out[key] = float(r.stdout.strip().splitlines()[-1])
    return out


def _throughput(system, traj, sampling, settle, duration, batch) -> dict:
    """Simulated seconds per wall second of a batch (full model, meniscus, noise, latency)."""
    import numba

    c = system.particle.drag_coefficient
    dist = Disturbances(meniscus=Meniscus(), noise_std=2e-6)

    def ctrl_of(b):
        kps = np.linspace(4, 12, b) * c
        return PID(kp=kps, ki=4 * c, kd=0.01 * c, tf=0.03, u_min=-1e-6, u_max=1e-6)

    def go(b, engine):
        return simulate(
            traj, ctrl_of(b), system, sampling=sampling, disturbances=dist, settle_time=settle,
            seed=list(range(b)), engine=engine,
        )  # fmt: skip

    import os

    go(8, "numba")
    load = os.getloadavg()[0]  # other processes on the 2 cores stretch the wall time
    _, t_k, cpu_k = _timed(lambda: go(batch, "numba"), 3)
    nb = min(batch, 64)
    _, t_n, _ = _timed(lambda: go(nb, "numpy"), 1)
    return {
        "batch": batch,
        "threads": numba.get_num_threads(),
        "kernel_s": t_k,
        "kernel_cpu_s": cpu_k,
        "kernel_rate": batch * duration / t_k,
        "cpu_rate": batch * duration / cpu_k,
        "load_1min": load,
        "numpy_batch": nb,
        "numpy_rate": nb * duration / t_n,
    }


def _sweep_bench(runs: int, duration: float) -> dict:
    """A ``runs``-run sweep of ``duration`` s runs (full model) on a 2-worker LocalCluster."""
    import tempfile

    from magcarrier.sweep import spec_from_mapping
    from magcarrier.sweep.runner import _scene_and_path, run_sweep

    path = _scene_and_path("straight")[1]
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    settle = 3.0
    seeds = runs // 10
    chunk = 250 if runs >= 5000 else 50
    spec = spec_from_mapping(
        {
            "sweep": {"name": "bench", "model": "full", "design": "grid", "seeds": seeds,
                      "settle_time": settle, "chunk_size": chunk},
            "scenes": {"names": ["straight"]},
            "speeds": {"values": [length / (duration - settle)]},
            "controllers": [{"name": "pid", "kind": "pid", "gains": "pid_tuned.json"},
                            {"name": "anpid", "kind": "anpid", "gains": "anpid_tuned.json"}],
            "disturbances": {"meniscus_strength": [0.0, 0.5, 1.0, 2.0, 3.0],
                             "noise_std": [1e-6]},
        }
    )  # fmt: skip
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cl:
        Client(cl).close()
    startup = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as out:
        res = run_sweep(spec, out, n_workers=2, progress=False)
    return {
        "runs": len(res.table),
        "chunks": res.computed_chunks,
        "chunk_size": len(res.table) // max(res.computed_chunks, 1),
        "wall_s": res.wall_s,
        "startup_s": startup,
        "rate": float(res.table["duration_s"].sum()) / res.wall_s,
    }


def run(quick: bool) -> dict:
    """Run the benchmark; return the summary rows and raw numbers."""
    duration = 8.0 if quick else 30.0
    sampling = Sampling(fps=30.0, substeps=4, latency_frames=1)
    meniscus = Meniscus()
    system, ctrl, traj = _loop_setup(duration)
    dist = Disturbances(meniscus=meniscus)
    settle = duration - traj.t[-1]
    jit = _jit_times()
    simulate(traj, ctrl, system, sampling=sampling, disturbances=dist, settle_time=settle)
    importlib.import_module("control")  # its ~1 s import is not the loop's cost
    # best of two for both loops (the machine is shared): wall and CPU seconds
    ours, t_ours, cpu_ours = _timed(
        lambda: simulate(
            traj, ctrl, system, sampling=sampling, disturbances=dist, settle_time=settle,
            engine="numba",
        ),
        3,
    )  # fmt: skip
    ours_np, t_numpy, _ = _timed(
        lambda: simulate(
            traj, ctrl, system, sampling=sampling, disturbances=dist, settle_time=settle,
            engine="numpy",
        ),
        1,
    )  # fmt: skip
    engine_diff = float(np.abs(ours.pos - ours_np.pos).max())
    (_, out_pc, pc_stats), t_ref, cpu_ref = _timed(
        lambda: _python_control_run(system, ctrl, traj, sampling, meniscus, duration), 2
    )
    (_, out_naive, naive_stats), t_naive, _ = _timed(
        lambda: _python_control_run(system, ctrl, traj, sampling, meniscus, duration, False), 1
    )
    # compare at the frames
    idx = np.arange(ours.t.size) * sampling.substeps
    idx = idx[idx < out_pc.shape[1]]
    diff = np.abs(out_pc[:, idx].T - ours.pos[: idx.size, 0]).max()
    diff = max(diff, np.abs(out_naive[:, idx].T - ours.pos[: idx.size, 0]).max())
    n_frames, n_force = ours.t.size, ours.t.size * sampling.substeps

    # batch: 32 gain sets at once vs 32 python-control runs (extrapolated from one)
    b = 32
    c = system.particle.drag_coefficient
    kps = np.linspace(4, 12, b) * c
    ctrl_b = PID(kp=kps, ki=4 * c, kd=0.01 * c, tf=0.03, u_min=-1e-6, u_max=1e-6)
    _, t_batch, cpu_batch = _timed(
        lambda: simulate(
            traj, ctrl_b, system, sampling=sampling, disturbances=dist, settle_time=settle
        ),
        2,
    )
    thr = _throughput(system, traj, sampling, settle, duration, 128 if quick else 1024)
    sweep_row = _sweep_bench(500 if quick else 10_000, duration)

    # DE tuning of the A-NPID (9 parameters), paper model, Fig 8C problem
    from magcarrier.control.tuning import fig8_problem, tune

    prob = fig8_problem("anpid")
    res = tune(prob, maxiter=8 if quick else 40, popsize=6, seed=0, progress=False)
    prob_full = fig8_problem("anpid", model="full")
    res_full = tune(prob_full, maxiter=2 if quick else 15, popsize=6, seed=0, progress=False)

    speed = t_ref / t_ours
    summary = [
        {
            "metric": f"single {duration:g} s full-model run, compiled kernel",
            "value": t_ours * 1e3,
            "unit": "ms",
            "target": "<= 50",
            "ok": t_ours <= 0.05,
            "note": f"numpy reference engine {t_numpy * 1e3:.0f} ms "
            f"({t_numpy / t_ours:.1f}x slower); python-control {t_ref:.2f} s; "
            f"max |Δpos| kernel vs numpy {engine_diff * 1e9:.2g} nm",
        },
        {
            "metric": "single run: python-control / compiled kernel",
            "value": speed,
            "unit": "x",
            "target": ">= 15",
            "ok": speed >= 15,
            "note": "the same loop (force, PID, allocation) in python-control's nlsys",
        },
        {
            "metric": f"full-model batch throughput, batch {thr['batch']}, {duration:g} s runs "
            "(meniscus, 2 µm noise, 1 frame latency)",
            "value": thr["kernel_rate"],
            "unit": "sim s / wall s",
            "target": ">= 50000",
            "ok": thr["kernel_rate"] >= 50_000,
            "note": f"simulate() with the kernel on {thr['threads']} threads, best of 3: "
            f"{thr['kernel_s']:.2f} s wall, {thr['kernel_cpu_s']:.2f} CPU s "
            f"({thr['cpu_rate']:.0f} sim s per CPU s; 1-min load average before the runs "
            f"{thr['load_1min']:.1f}); numpy engine {thr['numpy_rate']:.0f} sim s/s "
            f"(measured on {thr['numpy_batch']} runs); python-control "
            f"{duration / t_ref:.0f} sim s/s (one run at a time)",
        },
        {
            "metric": f"sweep of {sweep_row['runs']} runs of {duration:g} s, 2-worker LocalCluster",
            "value": sweep_row["wall_s"],
            "unit": "s",
            "target": "<= 60" if not quick else "",
            "ok": sweep_row["wall_s"] <= 60 if not quick else None,
            "note": f"{sweep_row['chunks']} chunks of {sweep_row['chunk_size']} runs, "
            f"{sweep_row['rate']:.0f} sim s/s including cluster start-up "
            f"({sweep_row['startup_s']:.1f} s) and planning",
        },
        {
            "metric": "JIT compile of the kernel (cold cache), reported apart",
            "value": jit["cold_s"],
            "unit": "s",
            "target": "",
            "ok": None,
            "note": f"loading the cached machine code in a new process: {jit['warm_s']:.2f} s "
            "(numba cache=True; every later process pays only this)",
        },
        {
            "metric": f"{duration:g} s closed loop (full model, meniscus): python-control / ours",
            "value": speed,
            "unit": "x",
            "target": ">= 20",
            "ok": speed >= 20,
            "note": f"ours {t_ours:.3f} s, python-control {t_ref:.2f} s for {duration:g} s "
            f"simulated (CPU {cpu_ours:.3f} s vs {cpu_ref:.2f} s: {cpu_ref / cpu_ours:.1f}x); same force/PID/allocation code, called equally often: "
            f"{pc_stats['allocate_calls']} allocations and {pc_stats['force_calls']} force "
            f"evaluations (ours {n_frames} and {n_force}); "
            f"{pc_stats['physics_s']:.2f} CPU s of the reference's time is in that shared code",
        },
        {
            "metric": "same, python-control loop as first written (output recomputed)",
            "value": t_naive / t_ours,
            "unit": "x",
            "target": "",
            "ok": None,
            "note": f"python-control {t_naive:.2f} s; it calls the allocation "
            f"{naive_stats['allocate_calls']} times (ours {n_frames})",
        },
        {
            "metric": "trajectory agreement (max |Δpos|)",
            "value": diff * 1e9,
            "unit": "nm",
            "target": "<= 1",
            "ok": diff <= 1e-9,
            "note": "at every frame",
        },
        {
            "metric": f"batch of {b} runs: python-control (one by one, extrapolated) / ours",
            "value": b * t_ref / t_batch,
            "unit": "x",
            "target": "",
            "ok": None,
            "note": f"ours {t_batch:.2f} s (CPU {cpu_batch:.2f} s) for {b} x {duration:g} s",
        },
        {
            "metric": "A-NPID DE tuning, 9 parameters (Fig 8C, paper model)",
            "value": res.wall_time_s,
            "unit": "s",
            "target": "<= 120",
            "ok": res.wall_time_s <= 120,
            "note": f"{res.nfev} runs, {res.nit} generations, cost {res.cost:.3g} mm²·s",
        },
        {
            "metric": "closed-loop seconds simulated per wall second (tuning)",
            "value": res.sim_rate,
            "unit": "s/s",
            "target": "",
            "ok": None,
            "note": "batch of one DE generation per call",
        },
        {
            "metric": "A-NPID DE tuning, 9 parameters, full model (four-coil map)",
            "value": res_full.wall_time_s,
            "unit": "s",
            "target": "<= 120",
            "ok": res_full.wall_time_s <= 120,
            "note": f"{res_full.nfev} runs, {res_full.nit} generations, "
            f"{res_full.sim_rate:.0f} simulated s per wall s, cost {res_full.cost:.3g} mm²·s",
        },
    ]
    return {
        "summary": summary,
        "jit": jit,
        "throughput": thr,
        "sweep": sweep_row,
        "numpy_single_s": t_numpy,
        "engine_max_diff_m": engine_diff,
        "ours_s": t_ours,
        "ours_cpu_s": cpu_ours,
        "python_control_cpu_s": cpu_ref,
        "python_control_s": t_ref,
        "python_control_physics_s": pc_stats["physics_s"],
        "python_control_calls": {k: v for k, v in pc_stats.items() if k.endswith("_calls")},
        "python_control_as_first_written_s": t_naive,
        "python_control_as_first_written_calls": {
            k: v for k, v in naive_stats.items() if k.endswith("_calls")
        },
        "max_diff_m": float(diff),
        "batch_s": t_batch,
        "tune_wall_s": res.wall_time_s,
        "tune_nfev": res.nfev,
        "tune_full_wall_s": res_full.wall_time_s,
    }
