"""The processes the suite starts get Ctrl-C's default disposition, however the suite itself was
started (tests/conftest.py): a suite run as a background job of a shell without job control
inherits SIGINT ignored, and every Ctrl-C test of a process it starts would then test nothing."""
from __future__ import annotations

import signal
import subprocess
import sys


def test_a_process_the_suite_starts_turns_ctrl_c_into_keyboardinterrupt():
    code = "import signal; print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "True", (out.stdout, out.stderr)


def test_the_suite_itself_is_not_ignoring_ctrl_c():
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
