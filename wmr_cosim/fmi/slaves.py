"""The fmpy slave that drives an FMU of a supported kind (the class named in :data:`.kinds.KINDS`)."""
from __future__ import annotations

from .kinds import kind_of


def new_slave(md, unzip_directory: str, instance_name: str, kind=None):
    """fmpy's slave object for the FMU described by ``md`` (an fmpy ``ModelDescription``), unpacked
    in ``unzip_directory``, named ``instance_name``, driven as ``kind`` (by default
    :func:`.kinds.kind_of`'s); not yet instantiated."""
    kind = kind or kind_of(md)
    interface = getattr(md, kind.description_attribute)
    return kind.slave_class()(guid=md.guid, unzipDirectory=unzip_directory,
                              modelIdentifier=interface.modelIdentifier, instanceName=instance_name)
