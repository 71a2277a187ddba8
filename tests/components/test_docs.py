"""docs/parameters.md is generated from the dataclasses and must be current."""
from pathlib import Path

from wmr_cosim.components.docs import render

ROOT = Path(__file__).resolve().parents[2]


def test_parameter_docs_are_current():
    assert (ROOT / "docs" / "parameters.md").read_text() == render(), \
        "docs/parameters.md is stale: run `python -m wmr_cosim.components.docs`"
