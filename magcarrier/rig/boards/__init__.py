"""Boards without hardware, for tests, CI and the simulated rig.

* :mod:`~magcarrier.rig.boards.simboard` — the real firmware in the simavr AVR simulator,
  behind a pseudo-terminal;
* :mod:`~magcarrier.rig.boards.standin` — a Python board speaking the same protocol, for
  machines without simavr;
* :mod:`~magcarrier.rig.boards.simulated_rig` — either board with a simulated plant and
  camera: :class:`SimRig` runs the unchanged host loop end to end.

The top room: it may import :mod:`~magcarrier.rig.link`, :mod:`~magcarrier.rig.run` and
:mod:`~magcarrier.rig.calibration`, and none of them imports it.
"""
