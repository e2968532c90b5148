"""Fig 3: the field of one coil on its axis (Eq 8).

Inputs are SI; axes in mm, mT, T/m, T²/m.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

__all__ = ["plot_fig03_axial_field"]


def plot_fig03_axial_field(z: ArrayLike, b: ArrayLike, db_dz: ArrayLike, current: float) -> Figure:
    """Fig 3 A–C: ``B``, ``∂B/∂x`` and ``∂(B²)/∂x`` on the coil axis.

    Parameters
    ----------
    z : array_like, shape (n,)
        Distance from the coil face (m).
    b : array_like, shape (n,)
        Axial field (T).
    db_dz : array_like, shape (n,)
        Its derivative along the axis, away from the coil (T/m).
    current : float
        The current (A), for the title.
    """
    z = np.asarray(z)
    b = np.asarray(b)
    db = np.asarray(db_dz)
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    ax[0].plot(z * 1e3, b * 1e3)
    ax[0].set(xlabel="x (mm)", ylabel="B (mT)", title="(A) B on the axis")
    ax[1].plot(z * 1e3, db)
    ax[1].set(xlabel="x (mm)", ylabel="∂B/∂x (T/m)", title="(B) ∇B")
    ax[2].plot(z * 1e3, 2 * b * db)
    ax[2].set(xlabel="x (mm)", ylabel="∂(B²)/∂x (T²/m)", title="(C) ∇(B²)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"Eq 8 at I = {current:g} A (x away from the coil face)")
    return fig
