"""The ``wmr-cosim`` command line: the top layer, which mounts the applications.

One module per command group, each with a ``register`` function that adds its subcommands to
the parser and binds their handlers (``set_defaults(handler=...)``):

* :mod:`.run`: ``run``, ``validate``, ``plot``;
* :mod:`.fmus`: ``build``, ``examples``, ``host-env``;
* :mod:`.ssp`: ``export-ssp``, ``import-ssp``;
* :mod:`.paper`: ``paper`` (:mod:`wmr_cosim.paper`);
* :mod:`.sweep`: ``sweep`` (:mod:`wmr_cosim.sweep`);
* :mod:`.hil`: ``emulate-hardware`` (:mod:`wmr_cosim.hil`);
* :mod:`.info`: ``info``, an FMU's or a system file's variables;
* :mod:`.check`: ``check-hardware``, a robot side's conformance to protocol v2 (:mod:`wmr_cosim.hil.check`);
* :mod:`.docs`: ``docs``, the documentation pages shipped in the wheel;
* :mod:`.common`: what they share (``--fmus``, ``--debug``, loading a system file);
* ``__main__``: ``python -m wmr_cosim.cli``;
* :mod:`.app`: the parser assembled from the modules above, ``--version`` and the error handling.

This module holds only :func:`main`, which imports :mod:`.app` inside its Ctrl-C guard.
Exit status 0 on success, 2 on a user error (one line on stderr, no traceback unless
``--debug``), 130 when interrupted by Ctrl-C (results kept).
The modules behind ``build``, ``host-env`` and the SSP commands are imported only when
those commands run, so the rest works without them.
"""
from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``wmr-cosim``; returns the exit status (as the program itself it does not
    return: :func:`wmr_cosim.cli.app.main`)."""
    as_program = argv is None and getattr(sys.modules.get("__main__"), "main", None) is main
    try:
        # numpy, fmpy and the master load here: a Ctrl-C this early is still "interrupted", 130
        from . import app
    except KeyboardInterrupt:
        print("wmr-cosim: interrupted", file=sys.stderr)
        return 130
    return app.main(argv, as_program=as_program)

