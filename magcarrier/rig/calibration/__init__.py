"""Calibrating the rig's plant from the particle's own motion.

* :mod:`~magcarrier.rig.calibration.calibration_protocol` — the excitation a calibration
  run drives (positions, pulses) on the ordinary loop;
* :mod:`~magcarrier.rig.calibration.plant_fit` — fits the coil factors and the latency to
  a calibration dataset (weighted least squares, sandwich standard errors);
* :mod:`~magcarrier.rig.calibration.plant_calibration` — the result, saved as
  ``calibration.json`` and read back by a run;
* :mod:`~magcarrier.rig.calibration.field_fit` — the calibrated field model.

Imports :mod:`magcarrier.rig.link` and :mod:`magcarrier.rig.run`; nothing here is
imported eagerly.
"""
