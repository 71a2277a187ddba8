"""Fixtures for the whole suite."""
from __future__ import annotations

import signal

import pytest

# Many tests send Ctrl-C (SIGINT) to a wmr-cosim process they start and check what it does. A
# suite started as a background job of a shell without job control (`cmd &` in a script,
# `nohup`, some CI runners) inherits SIGINT ignored, and so would every process it starts: the
# emulator's Ctrl-C then did nothing and its test timed out (seen in forced-load runs, issue 30).
# A Python handler, unlike an ignored signal, is not inherited across exec: with it here, the
# processes the tests start get SIGINT's default, as from a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _run_in_a_temporary_folder(tmp_path, monkeypatch):
    """Every test runs in its own empty working folder, so a default output (results/<name>.csv
    under the current folder) never lands in the checkout."""
    monkeypatch.chdir(tmp_path)
