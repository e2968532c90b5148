"""The lab rig: serial link to the firmware, cameras, the control loop, datasets.

``magcarrier.rig.load(path)`` reads a recorded run (see :mod:`magcarrier.rig.dataset`).
"""

from __future__ import annotations

from typing import Any

__all__ = ["load"]


def load(path: Any) -> Any:
    """Load a recorded run folder; see :func:`magcarrier.rig.dataset.load`."""
    from magcarrier.rig.dataset import load as _load

    return _load(path)
