"""Physics: coil fields, the iron core, the particle and the actuation map (SI units).

:class:`Coil` is one electromagnet (current loops summed, iron-core factor),
:class:`CoilArray` the four around the reservoir, :class:`Particle` the paramagnetic
microcarrier (force ``F = V χ/(2 µ0) ∇|B|²``), :class:`ActuationMap` the tabulated
per-coil force channels the controller inverts, :func:`fit_eq9` the paper's Eq 9 cubic.
"""

from magcarrier.physics.actuation import ActuationMap
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import COIL_NAMES, CoilArray
from magcarrier.physics.eq9_fit import CubicFit, FitRange, fit_eq9
from magcarrier.physics.iron_core import CoreModel
from magcarrier.physics.loops import MU0
from magcarrier.physics.particle import Particle

__all__ = [
    "COIL_NAMES",
    "MU0",
    "ActuationMap",
    "Coil",
    "CoilArray",
    "CoreModel",
    "CubicFit",
    "FitRange",
    "Particle",
    "fit_eq9",
]
