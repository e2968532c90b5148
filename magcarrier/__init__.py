"""magcarrier: navigation and control of magnetic microcarriers.

Reproduces "Autonomous navigation and control of magnetic microcarriers using
potential field algorithm and adaptive non-linear PID" and drives the real rig.
All quantities inside the package are SI (m, s, A, T, N, kg); mm, µm and mT
appear only at the edges (plots, tables, CLI flags that say so).

The everyday names, one import away (each lives in its layer's subpackage):

=================  =============================================  ==========================
name               what                                           home
=================  =============================================  ==========================
``Coil``           one iron-core electromagnet (field, gradient)  :mod:`magcarrier.physics`
``CoilArray``      the four coils around the reservoir            :mod:`magcarrier.physics`
``Particle``       the paramagnetic microcarrier                  :mod:`magcarrier.physics`
``Scene``          reservoir, obstacles, start and goal           :mod:`magcarrier.planning`
``plan``           the APF path planner (Eq 15-22)                :mod:`magcarrier.planning`
``Trajectory``     a timed reference along a path                 :mod:`magcarrier.planning`
``PID``            per-axis PID (Eq 23)                           :mod:`magcarrier.control`
``NPID``           non-linear PID (Eq 24-27)                      :mod:`magcarrier.control`
``ANPID``          adaptive non-linear PID, MIT rule (Eq 28-34)   :mod:`magcarrier.control`
``System``         plant, coils and camera of a closed loop       :mod:`magcarrier.control`
``simulate``       batch closed-loop simulation                   :mod:`magcarrier.control`
``detect``         find the particle in a camera frame            :mod:`magcarrier.vision`
``Tracker``        Kalman tracker of the detections               :mod:`magcarrier.vision`
=================  =============================================  ==========================

Examples
--------
>>> import magcarrier as mc
>>> from magcarrier.planning import find_scene
>>> scene = mc.Scene.load(find_scene("paper"))  # data/scenes/paper.toml
>>> res = mc.plan(scene)
>>> res.reached
True
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

from magcarrier.lazy import lazy_exports

try:
    __version__ = version("magcarrier")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

#: Public name → the module defining it. Loaded on first access (PEP 562) rather than
#: at import: every ``magcarrier.*`` import, the ``magcarrier`` command's start-up
#: (``magcarrier --help``) and the rig tools run this file, and eager imports would make
#: each of them pay for scipy, OpenCV and filterpy (about 1-2 s on this machine).
_LAZY: dict[str, str] = {
    "Coil": "magcarrier.physics.coil",
    "CoilArray": "magcarrier.physics.coil_array",
    "Particle": "magcarrier.physics.particle",
    "Scene": "magcarrier.planning.scene",
    "plan": "magcarrier.planning.apf",
    "Trajectory": "magcarrier.planning.trajectory",
    "PID": "magcarrier.control.controllers",
    "NPID": "magcarrier.control.controllers",
    "ANPID": "magcarrier.control.controllers",
    "System": "magcarrier.control.simulator",
    "simulate": "magcarrier.control.simulator",
    "detect": "magcarrier.vision.detect",
    "Tracker": "magcarrier.vision.tracker",
}

__all__ = [
    "ANPID",
    "NPID",
    "PID",
    "Coil",
    "CoilArray",
    "Particle",
    "Scene",
    "System",
    "Tracker",
    "Trajectory",
    "__version__",
    "detect",
    "plan",
    "simulate",
]

if TYPE_CHECKING:  # the same names, for type checkers and IDEs
    from magcarrier.control.controllers import ANPID, NPID, PID
    from magcarrier.control.simulator import System, simulate
    from magcarrier.physics.coil import Coil
    from magcarrier.physics.coil_array import CoilArray
    from magcarrier.physics.particle import Particle
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.vision.detect import detect
    from magcarrier.vision.tracker import Tracker


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
