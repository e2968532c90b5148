"""magcarrier: navigation and control of magnetic microcarriers.

Reproduces "Autonomous navigation and control of magnetic microcarriers using
potential field algorithm and adaptive non-linear PID" and drives the real rig.
All quantities inside the package are SI (m, s, A, T, N, kg); mm, µm and mT
appear only at the edges (plots, tables, CLI flags that say so).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("magcarrier")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = ["__version__"]
