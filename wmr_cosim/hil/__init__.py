"""Hardware in the loop, robot side: the emulator behind ``wmr-cosim emulate-hardware``.

:mod:`.emulator` serves ``wmr_cosim.components.plant.WmrPlant`` behind the RemotePlant UDP
protocol of ``wmr_cosim.components.hil`` (docs/hil.md), with fault injection. The host side
of the link is the ``RemotePlant`` FMU (``wmr_cosim.fmus.remote_plant_fmu``).
"""
