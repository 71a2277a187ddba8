"""Hardware in the loop, robot side (an application: ``wmr-cosim emulate-hardware``, mounted by
``wmr_cosim.cli.hil``, and ``wmr-cosim check-hardware``, by ``wmr_cosim.cli.check``).

* :mod:`.emulator`: :class:`~.emulator.HardwareEmulator` serves
  ``wmr_cosim.components.plant.WmrPlant`` behind the RemotePlant UDP protocol of
  ``wmr_cosim.components.hil`` (docs/hil.md), in lockstep or real time, with fault injection
  (loss, delay, jitter, disconnection).
* :mod:`.check`: ``wmr-cosim check-hardware``, a conformance check of a robot side: its own
  client (:mod:`.check_client`) drives the robot through every rule (:mod:`.check_rules`) and
  reports a pass/fail row per rule.

The host side of the link is the ``RemotePlant`` FMU (``wmr_cosim.fmus.remote_plant_fmu``).
"""
