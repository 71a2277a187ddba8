"""Hardware in the loop, robot side (an application: ``wmr-cosim emulate-hardware``, mounted by
``wmr_cosim.cli.hil``).

* :mod:`.emulator`: :class:`~.emulator.HardwareEmulator` serves
  ``wmr_cosim.components.plant.WmrPlant`` behind the RemotePlant UDP protocol of
  ``wmr_cosim.components.hil`` (docs/hil.md), in lockstep or real time, with fault injection
  (loss, delay, jitter, disconnection).

The host side of the link is the ``RemotePlant`` FMU (``wmr_cosim.fmus.remote_plant_fmu``).
"""
