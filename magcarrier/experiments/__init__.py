"""Experiments: one module per figure or study, all of the same small shape.

Each ``magcarrier.experiments.<name>`` module holds

* ``Params`` — a frozen dataclass of the experiment's inputs (SI units), validated at
  construction (:class:`magcarrier.validation.ParameterError` naming the parameter);
* ``Result`` — a dataclass of what was computed;
* ``run(params) -> Result`` — the computation, calling the layers (physics, planning,
  control, vision, rig); the only place an experiment's logic lives;
* ``section(result) -> (rows, notes)`` — the report rows (:class:`~magcarrier.reporting.report.Row`)
  and the Markdown notes, every number in the notes formatted from ``result``;
* ``tables(result) -> {name: {column: array}}`` — CSV tables, units in the column names;
* ``figures(result) -> {stem: Figure}`` — the figures, drawn by the plotting module of
  the same name (:mod:`magcarrier.plotting`), saved as ``<stem>.png``.

A notebook is its ``parameters`` cell plus
``res = <name>.run(<name>.Params(...))`` and
:func:`magcarrier.reporting.publish.publish` ``(<name>, res, out_dir, key, title)``.

The modules are imported by name (``from magcarrier.experiments import coil_field``);
this package imports none of them itself, so importing one experiment does not pay
for the others.
"""
