"""Benchmark: four-coil field and ∇|B|² on the reservoir grid vs magpylib.

* ours: :meth:`CoilArray.field_and_jacobian` (exact loop sum, analytic Jacobian) and
  ``∇|B|² = 2 Jᵀ B`` on a 201 × 201 grid of the 10 × 10 mm reservoir, all four coils
  at once. Nothing is cached between calls: each call finds the distinct
  ``(ρ, ζ)`` pairs of the 4 × 40,401 points against the 100 loop planes (the four
  coils see the same pairs on this symmetric grid, and the 0.05 mm grid pitch
  divides the 0.7 mm wire pitch), evaluates those once for the 14 radii, and
  gathers. The first call only adds import/warm-up cost, reported separately.
* magpylib, same 5,600 loops (``magpylib.func.circle_field``, vectorised over
  loop × point pairs): on a random subset of the grid points (its memory grows as
  points × loops), time extrapolated linearly to the whole grid; field only (it has
  no gradient), so the ratio favours magpylib.
* magpylib on the *same distinct (ρ, ζ) pairs* ours evaluates (the fair row): the
  pairs are found independently here (``np.unique`` of the quantised coil-frame
  ``(ρ, z + depth)`` over the four coils and the loop planes), and magpylib evaluates
  every pair for the 14 radii, one call (field only); ours does the same work plus the
  de-duplication, the Jacobian and the gather.
* magpylib's fastest approximation: one ``magpylib.func.cylinder_field`` magnet per
  winding layer (a current sheet K = I/d_w ≡ uniformly magnetised cylinder,
  polarisation μ0 K), 56 magnets on the whole grid; its difference from the loop
  sum is reported, not targeted.
* the wall time of the three field notebooks (coil field, curve fit, force maps;
  ``python -m magcarrier.cli.figures``), full mode only.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import magpylib
import numpy as np

from magcarrier.physics.coil_array import CoilArray, plane_grid
from magcarrier.physics.loops import MU0, grad_b2_from

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ["01_coil_field", "02_curve_fit", "03_force_maps"]


def _ours(array: CoilArray, pts: np.ndarray, currents: np.ndarray):
    b, jac = array.field_and_jacobian(pts, currents)
    return b, grad_b2_from(b, jac)


def _magpylib_loops(array: CoilArray, pts: np.ndarray, currents: np.ndarray) -> np.ndarray:
    coil = array.coil
    radii, depths = np.meshgrid(coil.loop_radii, coil.loop_depths, indexing="ij")
    radii, depths = radii.ravel(), depths.ravel()
    local = array.to_coil_frame(pts)  # (4, P, 3)
    out = np.zeros(pts.shape)
    n_l = radii.size
    for k in range(4):
        obs = np.repeat(local[k], n_l, axis=0)
        pos = np.zeros((obs.shape[0], 3))
        pos[:, 2] = np.tile(-depths, len(pts))
        b = magpylib.func.circle_field(
            "B", obs, np.tile(2 * radii, len(pts)), currents[k] * coil.core_factor, positions=pos
        )
        b_local = b.reshape(len(pts), n_l, 3).sum(axis=1)
        out += b_local @ array.rotations[k]
    return out


def _distinct_pairs(array: CoilArray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct coil-frame ``(ρ, ζ = z + depth)`` pairs of ``pts`` over the four coils
    and the loop planes (quantised at 1e-12 m as ours), found with ``np.unique``."""
    local = array.to_coil_frame(pts)  # (4, P, 3)
    rho = np.hypot(local[..., 0], local[..., 1]).ravel()
    z = local[..., 2].ravel()
    q = 1e-12
    pts_q = np.unique(np.stack([np.rint(rho / q), np.rint(z / q)], 1).astype(np.int64), axis=0)
    depth_q = np.rint(array.coil.loop_depths / q).astype(np.int64)
    pairs = np.stack(
        [np.repeat(pts_q[:, 0], depth_q.size), (pts_q[:, 1][:, None] + depth_q[None, :]).ravel()], 1
    )
    pairs = np.unique(pairs, axis=0)
    return pairs[:, 0] * q, pairs[:, 1] * q


def _magpylib_pairs(array: CoilArray, rho: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """magpylib's field of each of the 14 loop radii at every pair (one vectorised call)."""
    radii = array.coil.loop_radii
    n = rho.size
    obs = np.zeros((n * radii.size, 3))
    obs[:, 0] = np.repeat(rho, radii.size)
    obs[:, 2] = np.repeat(zeta, radii.size)
    return magpylib.func.circle_field("B", obs, np.tile(2 * radii, n), 1.0)


def _magpylib_cylinders(array: CoilArray, pts: np.ndarray, currents: np.ndarray) -> np.ndarray:
    coil = array.coil
    d = coil.wire_diameter
    n_r = coil.n_radial
    local = array.to_coil_frame(pts)
    out = np.zeros(pts.shape)
    p = len(pts)
    dims = np.tile(np.stack([2 * coil.loop_radii, np.full(n_r, coil.n_axial * d)], 1), (p, 1))
    centre = -(coil.loop_depths[0] + coil.loop_depths[-1]) / 2
    pos = np.zeros((p * n_r, 3))
    pos[:, 2] = centre
    for k in range(4):
        pol = np.zeros((p * n_r, 3))
        pol[:, 2] = MU0 * currents[k] * coil.core_factor / d
        obs = np.repeat(local[k], n_r, axis=0)
        b = magpylib.func.cylinder_field("B", obs, dims, pol, positions=pos)
        out += b.reshape(p, n_r, 3).sum(axis=1) @ array.rotations[k]
    return out


def _timed(fun, *args, repeat: int = 1):
    best = np.inf
    res = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fun(*args)
        best = min(best, time.perf_counter() - t0)
    return best, res


def _notebook_times() -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "magcarrier.cli.figures",
            "--kernel",
            "magcarrier",
            "--out",
            tmp,
        ]
        t0 = time.perf_counter()
        proc = subprocess.run(
            [*cmd, "--only", *NOTEBOOKS], cwd=ROOT, capture_output=True, text=True, check=True
        )
        total = time.perf_counter() - t0
    times = {"total_s": total}
    for line in proc.stdout.splitlines():
        if "done in" in line:
            times[f"nb{len(times)}_s"] = float(line.split("done in")[1].split()[0])
    return times


def run(quick: bool) -> dict:
    """Run the benchmark; ``quick`` shrinks the grid and the magpylib subset."""
    n = 41 if quick else 201
    n_sub = 60 if quick else 600
    array = CoilArray()
    currents = np.array([1.0, 0.4, 0.7, 0.2])
    _, grid_pts = plane_grid(5e-3, n)
    pts = grid_pts.reshape(-1, 3)

    t_first, _ = _timed(_ours, array, pts, currents)
    t_ours, (b, g) = _timed(_ours, array, pts, currents, repeat=3)

    rng = np.random.default_rng(0)
    sub = rng.choice(len(pts), n_sub, replace=False)
    t_mp_sub, b_mp = _timed(_magpylib_loops, array, pts[sub], currents)
    t_mp = t_mp_sub * len(pts) / n_sub
    err_loops = float(np.max(np.linalg.norm(b[sub] - b_mp, axis=1) / np.linalg.norm(b_mp, axis=1)))

    rho, zeta = _distinct_pairs(array, pts)
    t_mp_pairs, _ = _timed(_magpylib_pairs, array, rho, zeta)

    t_cyl, b_cyl = _timed(_magpylib_cylinders, array, pts, currents)
    err_cyl = float(np.max(np.linalg.norm(b_cyl - b, axis=1) / np.linalg.norm(b, axis=1)))

    summary = [
        {
            "metric": f"ours: 4-coil field + ∇B² on {n}×{n} grid",
            "value": t_ours,
            "unit": "s",
            "target": "<= 1 s",
            "ok": bool(t_ours <= 1.0),
            "note": f"best of 3; first call {t_first:.3g} s; nothing cached between calls",
        },
        {
            "metric": "max rel. difference vs magpylib circle_field (same loops)",
            "value": err_loops,
            "unit": "",
            "target": "<= 1e-6",
            "ok": bool(err_loops <= 1e-6),
            "note": f"{n_sub} random grid points × 5,600 loops",
        },
        {
            "metric": "magpylib circle_field, same loops, whole grid (extrapolated)",
            "value": t_mp,
            "unit": "s",
            "target": "",
            "ok": None,
            "note": f"{t_mp_sub:.3g} s for {n_sub} points, linear in points; field only",
        },
        {
            "metric": "speed-up vs magpylib on the same loops",
            "value": t_mp / t_ours,
            "unit": "×",
            "target": ">= 10",
            "ok": bool(t_mp / t_ours >= 10),
            "note": "ours includes the Jacobian and ∇B², magpylib the field only",
        },
        {
            "metric": "magpylib circle_field on the same distinct (ρ, ζ) pairs ours evaluates",
            "value": t_mp_pairs,
            "unit": "s",
            "target": "",
            "ok": None,
            "note": f"{rho.size:,} pairs × {array.coil.loop_radii.size} radii, field only; "
            f"ours / this = {t_ours / t_mp_pairs:.3g} (ours adds de-duplication, Jacobian, gather)",
        },
        {
            "metric": "magpylib Cylinder sheets (14 per coil), whole grid",
            "value": t_cyl,
            "unit": "s",
            "target": "",
            "ok": None,
            "note": f"max rel. difference from the loop sum {err_cyl:.2e} (sheet vs discrete turns)",
        },
    ]
    out = {
        "grid": n,
        "points": len(pts),
        "ours_s": t_ours,
        "ours_first_call_s": t_first,
        "magpylib_loops_subset_s": t_mp_sub,
        "magpylib_loops_extrapolated_s": t_mp,
        "magpylib_cylinders_s": t_cyl,
        "distinct_pairs": int(rho.size),
        "magpylib_same_pairs_s": t_mp_pairs,
        "ours_over_magpylib_same_pairs": t_ours / t_mp_pairs,
        "err_vs_magpylib_loops": err_loops,
        "err_cylinders_vs_loops": err_cyl,
        "grad_b2_max_T2_per_m": float(np.abs(g).max()),
    }
    if not quick:
        nb = _notebook_times()
        out["notebooks"] = nb
        summary.append(
            {
                "metric": "field, fit and force-map notebooks (make figures part)",
                "value": nb["total_s"],
                "unit": "s",
                "target": "< 60 s",
                "ok": bool(nb["total_s"] < 60),
                "note": "wall time incl. kernel start-up; per notebook: "
                + ", ".join(f"{v:.1f} s" for k, v in nb.items() if k != "total_s"),
            }
        )
    out["summary"] = summary
    return out
