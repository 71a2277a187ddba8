"""Fixtures for the whole suite."""
from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _run_in_a_temporary_folder(tmp_path, monkeypatch):
    """Every test runs in its own empty working folder, so a default output (results/<name>.csv
    under the current folder) never lands in the checkout."""
    monkeypatch.chdir(tmp_path)
