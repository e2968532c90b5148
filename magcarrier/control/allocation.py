"""Current allocation: per-axis controller commands to the four coil currents.

A coil only pulls, with a force that grows as I². For each axis the coil on the
side of the commanded sign is driven (coil order ``(+x, -x, +y, -y)``), the other
one is off, and the current is clipped to the drivers' ``i_max``:

* ``mode="force"`` — the command is a force (N). ``I = sqrt(|F| / (a·f))`` with
  ``a·f`` the single-coil force per A² along the axis at the particle's position
  (``actuation.unit_force(xy)``, Eq 10 evaluated with our field model), or the
  paper's constant ``a·b`` when ``actuation`` is ``None``. With a map and
  ``cross_terms=True`` (default) that first guess is refined by Newton's method on the
  exact bilinear force of the two driven coils,
  ``F = I_p² f_p + I_q² f_q + I_p I_q g`` with ``g = 2a(J_pᵀB_q + J_qᵀB_p)``: with both
  axes active the cross term is as large as the single-coil terms (at the centre it
  halves a diagonal force), so ignoring it (``cross_terms=False``, the paper's rule)
  mis-steers the particle. Where Newton fails to reduce the residual the first guess is
  kept.
* ``mode="paper"`` — the paper's reading: the controller output *is* the current
  (A); the coil on the side of its sign receives ``|u|``.

Saturation and the sign rule are visible in the returned currents.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import ParameterError, require, require_points, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.particle import Particle

__all__ = ["I_MAX", "allocate", "axis_currents"]

I_MAX = 2.0
"""Drivers' current limit, A."""


def axis_currents(currents: ArrayLike) -> NDArray[np.float64]:
    """Signed axis currents ``(I(+x) - I(-x), I(+y) - I(-y))``, A, shape (..., 2)."""
    i = np.asarray(currents, dtype=float)
    return np.stack([i[..., 0] - i[..., 1], i[..., 2] - i[..., 3]], axis=-1)


def allocate(
    command: ArrayLike,
    xy: ArrayLike,
    actuation: ActuationMap | None = None,
    particle: Particle | None = None,
    mode: Literal["force", "paper"] = "force",
    i_max: float = I_MAX,
    *,
    b: float | None = None,
    cross_terms: bool = True,
) -> NDArray[np.float64]:
    """Turn per-axis commands into four pulling-coil currents.

    Parameters
    ----------
    command : array_like, shape (..., 2)
        Per-axis command: force in N (``mode="force"``) or signed current in A
        (``mode="paper"``).
    xy : array_like, shape (..., 2)
        Particle position, m (the controller's estimate), used by ``"force"`` mode with
        an actuation map.
    actuation : ActuationMap, optional
        Per-coil force map; ``None`` uses the constant ``a·b`` (Eq 27).
    particle : Particle, optional
        The model particle (its ``magnetic_coefficient`` ``a``); needed in ``"force"`` mode.
    mode : {"force", "paper"}
        How the command is read (see the module docstring).
    i_max : float
        Current limit, A (> 0).
    b : float, optional
        ``b`` in T²/m when ``actuation`` is None; default
        :func:`magcarrier.paper.b_constant` ``("paper")``.
    cross_terms : bool
        Refine the currents for the x–y cross term of the force (``"force"`` mode with a map).

    Returns
    -------
    ndarray, shape (..., 4)
        Currents, A, in ``[0, i_max]``, at most one non-zero per axis pair.

    Raises
    ------
    ParameterError
        On an unknown ``mode``, ``i_max <= 0``, a missing particle, or commands that are
        not of shape (..., 2).
    """
    i_max = require_positive("i_max", i_max)
    u = require_points("command", command, dim=2)
    if mode == "paper":
        mag = np.abs(u)
    elif mode == "force":
        if particle is None:
            raise ParameterError("particle", None, "a Particle in mode 'force'")
        if actuation is None:
            if b is None:
                from magcarrier.paper import b_constant

                b = b_constant("paper")
            per_a2 = np.full(u.shape, particle.magnetic_coefficient * require_positive("b", b))
        else:
            p = require_points("xy", xy, dim=2)
            uf = np.asarray(actuation.unit_force(p, particle), dtype=float)  # (..., 4, 2) N/A²
            plus = np.stack([uf[..., 0, 0], uf[..., 2, 1]], axis=-1)
            minus = -np.stack([uf[..., 1, 0], uf[..., 3, 1]], axis=-1)
            per_a2 = np.where(u >= 0, plus, minus)
        # a coil whose pull along the axis is not positive there cannot help: leave it off
        ok = per_a2 > 0
        mag = np.where(ok, np.sqrt(np.abs(u) / np.where(ok, per_a2, 1.0)), 0.0)
        if actuation is not None and cross_terms:
            mag = _refine(u, p, mag, actuation, particle)
    else:
        raise ParameterError("mode", mode, "'force' or 'paper'")
    mag = np.minimum(mag, i_max)
    pos = np.where(u > 0, mag, 0.0)
    neg = np.where(u < 0, mag, 0.0)
    out = np.stack([pos[..., 0], neg[..., 0], pos[..., 1], neg[..., 1]], axis=-1)
    require(bool(np.all(np.isfinite(out))), "command", u, "finite")
    return out


def _refine(
    u: NDArray[np.float64],
    xy: NDArray[np.float64],
    mag: NDArray[np.float64],
    actuation: ActuationMap,
    particle: Particle,
    iterations: int = 8,
) -> NDArray[np.float64]:
    """Newton refinement of the two driven coils' currents for the exact bilinear force."""
    both = (u[..., 0] != 0) & (u[..., 1] != 0)
    if not np.any(both):
        return mag
    b, jac = actuation.unit_fields(xy)  # (..., 4, 2), (..., 4, 2, 2)
    b = np.broadcast_to(b, (*u.shape[:-1], 4, 2))
    jac = np.broadcast_to(jac, (*u.shape[:-1], 4, 2, 2))
    kp = np.where(u[..., 0] >= 0, 0, 1)[..., None, None]
    kq = np.where(u[..., 1] >= 0, 2, 3)[..., None, None]
    bp = np.take_along_axis(b, kp, axis=-2)[..., 0, :]
    bq = np.take_along_axis(b, kq, axis=-2)[..., 0, :]
    jp = np.take_along_axis(jac, kp[..., None], axis=-3)[..., 0, :, :]
    jq = np.take_along_axis(jac, kq[..., None], axis=-3)[..., 0, :, :]
    a2 = 2.0 * particle.magnetic_coefficient
    fp = a2 * np.einsum("...cj,...c->...j", jp, bp)
    fq = a2 * np.einsum("...cj,...c->...j", jq, bq)
    g = a2 * (np.einsum("...cj,...c->...j", jp, bq) + np.einsum("...cj,...c->...j", jq, bp))

    def resid(ip: NDArray, iq: NDArray) -> NDArray:
        return ip[..., None] ** 2 * fp + iq[..., None] ** 2 * fq + (ip * iq)[..., None] * g - u

    ip, iq = mag[..., 0].copy(), mag[..., 1].copy()
    r = resid(ip, iq)
    r0 = np.linalg.norm(r, axis=-1)
    tol = 1e-10 * np.linalg.norm(u, axis=-1)
    # Each run iterates until its own residual is within tolerance and is then frozen, so a
    # run's currents do not depend on the other runs of the batch (batch == single runs).
    active = both & (r0 > tol)
    for _ in range(iterations):
        if not np.any(active):
            break
        c1 = 2 * ip[..., None] * fp + iq[..., None] * g  # dF/dIp
        c2 = 2 * iq[..., None] * fq + ip[..., None] * g  # dF/dIq
        det = c1[..., 0] * c2[..., 1] - c2[..., 0] * c1[..., 1]
        ok = (np.abs(det) > 1e-300) & active
        sd = np.where(ok, det, 1.0)
        ip = np.where(
            ok, np.maximum(ip - (c2[..., 1] * r[..., 0] - c2[..., 0] * r[..., 1]) / sd, 0), ip
        )
        iq = np.where(
            ok, np.maximum(iq - (c1[..., 0] * r[..., 1] - c1[..., 1] * r[..., 0]) / sd, 0), iq
        )
        r = resid(ip, iq)
        active = ok & (np.linalg.norm(r, axis=-1) > tol)
    r1 = np.linalg.norm(resid(ip, iq), axis=-1)
    better = both & np.isfinite(r1) & (r1 < r0)
    out = mag.copy()
    out[..., 0] = np.where(better, ip, mag[..., 0])
    out[..., 1] = np.where(better, iq, mag[..., 1])
    return out
