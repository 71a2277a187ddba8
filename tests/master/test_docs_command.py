"""``wmr-cosim docs``: every documentation page is shipped and found, in a checkout as in a wheel
(tests/test_distribution.py checks the wheel)."""
from __future__ import annotations

from pathlib import Path

from wmr_cosim.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_docs_lists_every_page_with_its_path(capsys):
    assert main(["docs"]) == 0
    out = capsys.readouterr().out
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert len(pages) >= 10
    for page in pages:
        assert str((ROOT / "docs" / page).resolve()) in out, page


def test_docs_page_prints_its_path_or_text(capsys):
    assert main(["docs", "hil"]) == 0
    path = Path(capsys.readouterr().out.strip())
    assert path.resolve() == (ROOT / "docs" / "hil.md").resolve()
    assert main(["docs", "hil.md", "--show"]) == 0
    assert capsys.readouterr().out == (ROOT / "docs" / "hil.md").read_text(encoding="utf-8")


def test_an_unknown_page_is_one_line_naming_the_pages(capsys):
    assert main(["docs", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nope'" in err[0] and "hil" in err[0] and "interop" in err[0]
