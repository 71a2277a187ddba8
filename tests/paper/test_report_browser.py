"""report.html in a real browser: headless Chromium loads every figure, and the report folder
keeps a screenshot of the page (report_screenshot.png).

Skips locally without Chromium; under CI=true (where .ci/run installs Debian's chromium) a
missing browser is a failure."""
from __future__ import annotations

import os

import pytest

from wmr_cosim.paper import browser

from .test_paper import FIGURES

CHROMIUM = browser.find_chromium()


@pytest.fixture(scope="module")
def chromium():
    if CHROMIUM is None:
        if os.environ.get("CI") == "true":
            pytest.fail("Chromium is not installed (CI installs Debian's chromium: apt-get install -y chromium)")
        pytest.skip("no Chromium installed (apt-get install -y chromium)")
    return CHROMIUM


def test_the_check_notices_an_image_that_does_not_load(chromium, tmp_path):
    from PIL import Image

    Image.new("RGB", (30, 20), "white").save(tmp_path / "ok.png")
    page = tmp_path / "page.html"
    page.write_text('<!DOCTYPE html><html><body><img src="ok.png"><img src="missing.png"></body></html>')
    seen = browser.check_page(page, chromium)
    assert [(i["src"], i["width"], i["height"]) for i in seen["images"]] == [("ok.png", 30, 20), ("missing.png", 0, 0)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.png", "page.html"]   # the probe copy is gone


@pytest.mark.slow
def test_every_figure_of_the_report_loads_in_chromium(chromium, quick_report):
    out, _ = quick_report
    seen = browser.check_page(out / "report.html", chromium)
    srcs = [i["src"] for i in seen["images"]]
    assert srcs == [f"{stem}.png" for stem in FIGURES]
    for img in seen["images"]:
        assert img["complete"] and img["width"] > 1000 and img["height"] > 400, img
    assert seen["height"] > 5000   # the whole report, not an error page
    assert not list(out.glob(".report-check-*.html"))


@pytest.mark.slow
def test_report_folder_keeps_a_screenshot_of_the_page(chromium, quick_report):
    import numpy as np
    from PIL import Image

    out, _ = quick_report
    shot = out / "report_screenshot.png"
    assert shot.is_file(), "wmr-cosim paper renders report_screenshot.png when Chromium is installed"
    with Image.open(shot) as im:
        assert im.size[0] == browser.WIDTH and im.size[1] > 5000
        pixels = np.asarray(im.convert("L"), dtype=float)
    assert pixels.std() > 20   # text and figures, not a blank page
