"""Helpers shared by the control experiments (Fig 8, Fig 15 and the studies built on them),
kept importable from here for the studies:

* :func:`~magcarrier.planning.shipped.planned` — a shipped scene and its APF path (cached);
* :func:`~magcarrier.analysis.gain_sets.gain_set` — the loop-unit gains of
  ``data/gains/anpid_<name>.json``, whole or their linear (PID) part.
"""

from magcarrier.analysis.gain_sets import LINEAR_GAINS, gain_set
from magcarrier.planning.shipped import planned

__all__ = ["LINEAR_GAINS", "gain_set", "planned"]
