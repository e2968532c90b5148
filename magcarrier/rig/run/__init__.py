"""A run of the rig: camera in, currents out, every frame recorded.

* :mod:`~magcarrier.rig.run.cameras` — live, replayed and simulated cameras;
* :mod:`~magcarrier.rig.run.loop` — :class:`ControlLoop`, the camera-paced control loop;
* :mod:`~magcarrier.rig.run.session` — wires planner, controller, tracker and link into a
  loop, the same for hardware and the simulated rig;
* :mod:`~magcarrier.rig.run.dataset` — the recorder that never loses a row, ``load`` and
  the dataset states;
* :mod:`~magcarrier.rig.run.live_view` — the browser page of a running loop.

Imports :mod:`magcarrier.rig.link` only; nothing here is imported eagerly.
"""
