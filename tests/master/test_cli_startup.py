"""``wmr-cosim`` interrupted while it is still starting (importing numpy, fmpy and the master):
the one line and exit status 130 of any other Ctrl-C, no traceback (a busy machine takes a
noticeable part of a second for those imports, and Ctrl-C lands there)."""
from __future__ import annotations

import subprocess
import sys

import pytest

# A finder that raises KeyboardInterrupt when numpy is first imported: Ctrl-C at that moment.
CODE = """
import sys
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            raise KeyboardInterrupt
sys.meta_path.insert(0, Interrupt())
from wmr_cosim.cli import main
sys.exit(main(["validate", "no_such.toml"]))
"""


def test_ctrl_c_while_the_command_imports_is_an_interruption():
    proc = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr == "wmr-cosim: interrupted\n"


# Ctrl-C while the parser is built: it imports wmr_cosim.hil.robot for the emulator's option
# defaults, which a busy machine took long enough for the catalogue's 1 s Ctrl-C to land in
# (a traceback and no "interrupted" line, seen in a forced-load suite run, issue 30).
PARSER_CODE = """
import runpy, sys
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        if name == "wmr_cosim.hil.robot":
            raise KeyboardInterrupt
sys.meta_path.insert(0, Interrupt())
if sys.argv[1] == "program":
    sys.argv = ["wmr-cosim", "validate", "no_such.toml"]
    runpy.run_module("wmr_cosim.cli", run_name="__main__", alter_sys=True)
from wmr_cosim.cli import main
sys.exit(main(["validate", "no_such.toml"]))
"""


@pytest.mark.parametrize("form", ["program", "function"])
def test_ctrl_c_while_the_parser_is_built_is_an_interruption(form):
    proc = subprocess.run([sys.executable, "-c", PARSER_CODE, form], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr == "wmr-cosim: interrupted\n"


def test_importing_the_command_line_imports_nothing_heavy():
    code = "import sys, wmr_cosim.cli; print(sorted(m for m in ('numpy', 'fmpy', 'wmr_cosim.master') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr
