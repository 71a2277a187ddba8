"""The user documentation (Markdown), shipped in the wheel as package data ``wmr_cosim.docs``:
``wmr-cosim docs`` lists the pages and where they are installed, ``wmr-cosim docs hil`` prints
the path of ``hil.md``, ``--show`` its text."""
