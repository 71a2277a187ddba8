"""The blocks as FMI 2.0 co-simulation FMUs, built with pythonfmu over ``components/`` (and the
same blocks as FMI 3.0 with pythonfmu3: ``fmi3_base.py``, ``build --fmi-version 3``).

- ``base.py``: :class:`~wmr_cosim.fmus.base.ComponentSlave`, the FMI side shared by every block
  (variables registered from the component's parameter dataclass and name tuples, units,
  hidden-state save/restore, errors that name the variable and never crash the host).
- ``plant_fmu.py``, ``trajectory_fmu.py``, ``disturbance_fmu.py``: one thin slave class each.
- ``fmi3_base.py``: ``Fmi3Block``, in front of a slave class for FMI 3.0: pythonfmu3's calls onto the
  FMI 2.0 slave's, and the FMI 3.0 model description rendered from the same registration.
- ``build.py``: ``build_all`` / ``python -m wmr_cosim.fmus.build [--fmi-version 3]``, with ``REGISTRY``
  (FMU name -> module).

Adding an FMU (e.g. a controller): write ``fmus/<block>_fmu.py`` with a ``ComponentSlave``
subclass named like the FMU (set ``params_class``, ``input_names``/``input_units``,
``output_names``/``output_units``; implement ``make_component``, ``component_outputs`` and, for
a block with dynamics, ``advance``; ``component_state``/``restore_component_state`` default to
the component's ``get_state``/``set_state``), then add ``"<Name>": "<block>_fmu"`` to
``REGISTRY``. Nothing else changes: the build bundles it and the tests' registry check finds it.
"""

# The top-level fmus/ of a checkout is a symlink into wmr_cosim/: imported as "fmus" from the
# checkout's root it would be a second copy of every module (its own UserError class, ...).
if __name__ == "fmus":
    raise ImportError("import wmr_cosim.fmus, not fmus: the top-level fmus/ is a view of "
                      "wmr_cosim/fmus/ (README, Layout)")

