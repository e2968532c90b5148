"""The wire between host and board.

* :mod:`~magcarrier.rig.link.protocol_spec` — ``rig/protocol/protocol.toml`` as Python
  objects (standard library only: the firmware build loads it by path);
* :mod:`~magcarrier.rig.link.protocol` — the COBS/CRC frame codec;
* :mod:`~magcarrier.rig.link.link` — :class:`FirmwareLink`, the pyserial link with
  timeouts, retries and events;
* :mod:`~magcarrier.rig.link.coil_calibration` — the current → duty map whose duties a
  SET frame carries (it reads the spec's supply and coil constants, nothing else).

This room imports no other room of :mod:`magcarrier.rig`; it imports nothing here
eagerly, so ``import magcarrier.rig.link.protocol`` stays light.
"""
