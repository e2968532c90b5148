"""Experiments: one module per figure or study, all of the same small shape.

Each ``magcarrier.experiments.<name>`` module holds

* ``Params`` — a frozen dataclass of the experiment's inputs (SI units), validated at
  construction (:class:`magcarrier.validation.ParameterError` naming the parameter);
* ``Result`` — a dataclass of what was computed;
* ``run(params) -> Result`` — the computation, calling the layers (physics, planning,
  control, vision, rig, analysis); the only place an experiment's logic lives;
* ``tables(result) -> {name: {column: array}}`` — CSV tables, units in the column names.

What a reader sees is presented apart from the computation: its report section
``magcarrier.reporting.sections.<name>`` holds ``section(result) -> (rows, notes)`` (the
report rows, :class:`~magcarrier.reporting.report.Row`, and the Markdown notes, every
number formatted from ``result``) and ``figures(result) -> {stem: Figure}`` (drawn by the
plotting module of the same name, :mod:`magcarrier.plotting`, saved as ``<stem>.png``).

Shared by the experiments: :mod:`magcarrier.experiments._common` (the shipped scenes'
planned paths, the gain sets), :mod:`magcarrier.experiments.params` (the repeated
``Params`` checks) and :mod:`magcarrier.experiments.rig_calibration_record` (the saved
record of the calibration study). Analysis that is not one study's — statistics, study
records, the tracking-lag model — lives in :mod:`magcarrier.analysis`, and the tools an
experiment calls live in their layers (e.g. :mod:`magcarrier.vision.accuracy`,
:mod:`magcarrier.control.gain_batches`, :mod:`magcarrier.planning.curvature`).

A notebook is its ``parameters`` cell plus
``res = <name>.run(<name>.Params(...))`` and
:func:`magcarrier.reporting.publish.publish` ``(<name>, res, out_dir, key, title)``.

The modules are imported by name (``from magcarrier.experiments import coil_field``);
this package imports none of them itself, so importing one experiment does not pay
for the others.
"""
