"""Monte-Carlo robustness sweeps: a TOML spec run in vectorised chunks on dask.distributed.

* :mod:`magcarrier.sweep.spec` — the spec (:func:`load_spec`, :class:`SweepSpec`);
* :mod:`magcarrier.sweep.runner` — chunking, the dask run, atomic chunk files, resume
  (:func:`run_sweep`);
* :mod:`magcarrier.sweep.summary` — success rates and errors with 95 % intervals.

Command line: ``magcarrier sweep SPEC.toml --out DIR [--scheduler ADDRESS]``.
"""

from magcarrier.sweep.runner import SweepError, SweepResult, load_table, run_sweep
from magcarrier.sweep.spec import SweepSpec, load_spec, spec_from_mapping
from magcarrier.sweep.summary import summarize

__all__ = [
    "SweepError",
    "SweepResult",
    "SweepSpec",
    "load_spec",
    "load_table",
    "run_sweep",
    "spec_from_mapping",
    "summarize",
]
