"""Analysis the studies share: statistics, study records and the tracking-lag model.

* :mod:`~magcarrier.analysis.statistics` — intervals of a failure fraction and of a
  median, paired differences over plant draws with a bootstrap interval, the failure rule,
  relative paired changes and the share of an oracle's change;
* :mod:`~magcarrier.analysis.records` — versioned JSON records of a study's runs (written
  atomically, checked when read back);
* :mod:`~magcarrier.analysis.lag` — a closed loop's tracking as a first-order lag (the
  model, its fit, the ISE it implies), the start transient, scaling with speed (imported
  by name: it is not loaded with this package).

A layer below :mod:`magcarrier.experiments`: it imports no study, plotting, report or rig
module, so the library layers and the studies can both use it.
"""

from magcarrier.analysis.statistics import (
    CONFIDENCE,
    FAILURE_FACTOR,
    PairedDifference,
    failed_runs,
    failure_interval,
    median_interval,
    paired_difference,
)

__all__ = [
    "CONFIDENCE",
    "FAILURE_FACTOR",
    "PairedDifference",
    "failed_runs",
    "failure_interval",
    "median_interval",
    "paired_difference",
]
