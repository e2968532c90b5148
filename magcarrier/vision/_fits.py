"""Compiled least-squares fits of the detector (numba, cached on disk).

The small solvers that the sub-pixel stage (:mod:`magcarrier.vision._subpixel`: a plane,
a circle) and the edge reading (:mod:`magcarrier.vision._edges`: a lobe's vertex, a
blurred rim) both use: a 3×3 solve by Cramer's rule (:func:`solve3`), a symmetric
positive-definite solve by Cholesky factorisation (:func:`cholesky_solve`, for the damped
normal equations), the weighted parabola (:func:`quadratic_fit`) and the blurred
disk-with-rim fit (:func:`fit_rim`). They depend on nothing else of the detector.

The solves are written out rather than taken from ``numpy.linalg``: numba's LAPACK
bindings (``np.linalg.solve``, ``np.linalg.det``) add about 8 s to the first compile of
every process with a cold cache, for systems of 3 and 5 unknowns.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["cholesky_solve", "fit_rim", "quadratic_fit", "solve3"]


@numba.njit(cache=True)
def solve3(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[bool, NDArray[np.float64]]:
    """Solve the 3×3 system ``a x = b`` by Cramer's rule.

    Parameters
    ----------
    a : ndarray, shape (3, 3)
        Matrix (symmetric normal equations here).
    b : ndarray, shape (3,)
        Right-hand side.

    Returns
    -------
    ok : bool
        ``False`` when ``a`` is singular (relative determinant below 1e-14).
    x : ndarray, shape (3,)
        The solution (zeros when singular).
    """
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    scale = abs(a[0, 0] * a[1, 1] * a[2, 2]) + 1e-300
    x = np.zeros(3)
    if not abs(det) > 1e-14 * scale:
        return False, x
    c10 = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c12 = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c20 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c21 = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    x[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    x[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return True, x


@numba.njit(cache=True)
def cholesky_solve(
    a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[bool, NDArray[np.float64]]:
    """Solve ``a x = b`` for a symmetric positive-definite ``a`` by Cholesky factorisation.

    ``a = L Lᵀ`` (only the lower triangle of ``a`` is read), then two triangular solves.

    Parameters
    ----------
    a : ndarray, shape (N, N)
        Symmetric positive-definite matrix (damped normal equations here).
    b : ndarray, shape (N,)
        Right-hand side.

    Returns
    -------
    ok : bool
        ``False`` when ``a`` is not positive definite to working precision (a pivot at or
        below 1e-14 of its diagonal entry) or holds a NaN or an infinity.
    x : ndarray, shape (N,)
        The solution (zeros when not ``ok``).

    Examples
    --------
    >>> import numpy as np
    >>> ok, x = cholesky_solve(np.array([[4.0, 2.0], [2.0, 3.0]]), np.array([2.0, 1.0]))
    >>> bool(ok), np.round(x, 12).tolist()
    (True, [0.5, 0.0])
    """
    n = b.size
    low = np.zeros((n, n))
    x = np.zeros(n)
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        # `not d > …` is also true for a NaN pivot; an infinite entry gives an infinite or
        # NaN pivot, caught here or at the end
        if not d > 1e-14 * abs(a[j, j]) or not math.isfinite(d):
            return False, np.zeros(n)
        low[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    for i in range(n):
        if not math.isfinite(x[i]):
            return False, np.zeros(n)
    return True, x


@numba.njit(cache=True)
def quadratic_fit(
    x: NDArray[np.float64], y: NDArray[np.float64], w: NDArray[np.float64]
) -> tuple[bool, float, float, float]:
    """Weighted least-squares parabola ``c2 x² + c1 x + c0`` (``numpy.polyfit(x, y, 2, w=w)``).

    Minimises ``Σ (w_k (y_k - p(x_k)))²``, so ``w`` is 1 / the noise of each point.

    Parameters
    ----------
    x, y, w : ndarray, shape (N,)
        Abscissae, values and weights (N >= 3).

    Returns
    -------
    ok : bool
        ``False`` when the points do not determine a parabola.
    c2, c1, c0 : float
        Coefficients, highest power first.
    """
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for k in range(x.size):
        q = w[k] * w[k]
        xk = x[k]
        x2 = xk * xk
        a[0, 0] += q * x2 * x2
        a[0, 1] += q * x2 * xk
        a[0, 2] += q * x2
        a[1, 2] += q * xk
        a[2, 2] += q
        b[0] += q * x2 * y[k]
        b[1] += q * xk * y[k]
        b[2] += q * y[k]
    a[1, 1] = a[0, 2]
    a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
    ok, sol = solve3(a, b)
    return ok, sol[0], sol[1], sol[2]


@numba.njit(cache=True)
def _rim_model(
    r: NDArray[np.float64], prof: NDArray[np.float64], wt: NDArray[np.float64], q: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted residuals (N,) and Jacobian (5, N) of the blurred disk-with-rim model."""
    n = r.size
    s = abs(q[4]) + 0.1
    sw = 1.0 if q[3] > 0 else (-1.0 if q[3] < 0 else 0.0)
    ss = 1.0 if q[4] > 0 else (-1.0 if q[4] < 0 else 0.0)
    r_in = q[2] - abs(q[3])
    res = np.empty(n)
    jac = np.empty((5, n))
    c = 1.0 / (math.sqrt(2.0 * math.pi) * s)
    for k in range(n):
        z1 = (r[k] - q[2]) / s
        z2 = (r[k] - r_in) / s
        e1 = 0.5 * math.erfc(z1 / math.sqrt(2.0))
        e2 = 0.5 * math.erfc(z2 / math.sqrt(2.0))
        g1 = math.exp(-0.5 * z1 * z1) * c
        g2 = math.exp(-0.5 * z2 * z2) * c
        w = wt[k]
        res[k] = (q[0] * e1 + q[1] * e2 - prof[k]) * w
        jac[0, k] = e1 * w
        jac[1, k] = e2 * w
        jac[2, k] = (q[0] * g1 + q[1] * g2) * w
        jac[3, k] = -q[1] * g2 * sw * w
        jac[4, k] = (q[0] * g1 * z1 + q[1] * g2 * z2) * ss * w
    return res, jac


@numba.njit(cache=True)
def fit_rim(
    r: NDArray[np.float64],
    prof: NDArray[np.float64],
    wt: NDArray[np.float64],
    q0: NDArray[np.float64],
    iterations: int,
) -> tuple[bool, NDArray[np.float64]]:
    """Fit ``d_rim·E(r; R) + d_in·E(r; R - w)`` to a radial profile (``q = d_rim, d_in, R, w, s``).

    ``E(r; R) = Φ(-(r - R) / s)`` is a straight edge at ``R`` blurred by a Gaussian of σ
    ``s' = |s| + 0.1`` px. A fixed number of damped Gauss–Newton (Levenberg–Marquardt)
    steps from ``q0`` (the profile's crossings, close to the optimum: the fit only removes
    the blur's bias), so the cost is fixed and small.

    Parameters
    ----------
    r, prof, wt : ndarray, shape (N,)
        Bin radii (px), mean residuals (grey levels) and weights (1 / noise of the mean).
    q0 : ndarray, shape (5,)
        Start: rim and inner contrasts (grey levels), outer radius, rim width, blur (px).
    iterations : int
        Steps tried.

    Returns
    -------
    ok : bool
        ``False`` when the damped normal equations stopped being positive definite (a NaN,
        an infinity or a singular Jacobian).
    q : ndarray, shape (5,)
        The fitted parameters.
    """
    q = q0.copy()
    lam = 1e-3
    res, jac = _rim_model(r, prof, wt, q)
    sse = res @ res
    for _ in range(iterations):
        a = jac @ jac.T
        g = jac @ res
        damped = a.copy()
        for i in range(5):
            damped[i, i] += lam * (a[i, i] + 1e-12)
        solved, step = cholesky_solve(damped, -g)
        if not solved:
            return False, q
        res2, jac2 = _rim_model(r, prof, wt, q + step)
        sse2 = res2 @ res2
        if sse2 < sse:
            q, res, jac, sse, lam = q + step, res2, jac2, sse2, lam * 0.3
        else:
            lam *= 10.0
    return True, q
