"""Helpers shared by the control experiments, importable from here for the studies:
:func:`~magcarrier.planning.shipped.planned` (a shipped scene and its APF path, cached) and
:func:`~magcarrier.analysis.gain_sets.gain_set` (the loop-unit gains of a gain file)."""

from magcarrier.analysis.gain_sets import LINEAR_GAINS, gain_set
from magcarrier.planning.shipped import planned

__all__ = ["LINEAR_GAINS", "gain_set", "planned"]
