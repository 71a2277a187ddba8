"""The report as a browser shows it: headless Chromium (Debian's ``chromium`` package).

:func:`check_page` loads a page and reports, after the load event, every image with its
natural size (0 when it failed to load) and the page height; :func:`screenshot` renders the
whole page into a PNG. Both run Chromium headless, sandbox-less (root in CI), without
network, sync or component updates, in a throw-away profile, and stop its whole process
group on a time-out. ``WMR_COSIM_CHROMIUM`` names the browser binary (``none``: no browser).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import uuid
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--disable-extensions", "--mute-audio")
#: Width of the rendered page [CSS px]
WIDTH = 1100
#: Taller pages are rendered at a smaller device scale (GPU textures stop near 16384 px).
MAX_HEIGHT = 16000
TIMEOUT = 120.0

_CHECK = """<script>
window.addEventListener("load", function () {
  var out = {images: [], height: document.documentElement.scrollHeight};
  for (var i = 0; i < document.images.length; i++) {
    var im = document.images[i];
    out.images.push({src: im.getAttribute("src"), complete: im.complete,
                     width: im.naturalWidth, height: im.naturalHeight});
  }
  var pre = document.createElement("pre");
  pre.id = "wmr-cosim-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def find_chromium() -> str | None:
    """The Chromium (or Chrome) binary, or None."""
    env = os.environ.get("WMR_COSIM_CHROMIUM")
    if env is not None:
        return None if env.lower() in ("", "none") else env
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(chromium: str, args: list[str], timeout: float = TIMEOUT) -> str:
    with tempfile.TemporaryDirectory(prefix="wmr-cosim-chromium-") as profile:
        cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", *args]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True, cwd=profile)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)   # Chromium and its helper processes
            proc.communicate()
            raise RuntimeError(f"{chromium} did not finish within {timeout:g} s") from None
        finally:
            try:   # helpers left behind by a browser that exited
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    if proc.returncode != 0:
        tail = " ".join(err.split()[-40:])
        raise RuntimeError(f"{chromium} exited with status {proc.returncode}: {tail}")
    return out


def check_page(html: str | Path, chromium: str | None = None, width: int = WIDTH) -> dict:
    """Load ``html`` in headless Chromium; return ``{"images": [{src, complete, width,
    height}], "height": page height [px]}`` as seen after the load event (an image that did not
    load has width 0). The page is copied beside itself with a small script added (relative
    image paths resolve as in the original) and the copy removed."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise RuntimeError("no Chromium found (install Debian's chromium)")
    html = Path(html).resolve()
    text = html.read_text(encoding="utf-8")
    probe = html.with_name(f".{html.stem}-check-{uuid.uuid4().hex[:8]}.html")
    probe.write_text(text.replace("</body>", _CHECK + "\n</body>") if "</body>" in text else text + _CHECK,
                     encoding="utf-8")
    try:
        dom = _run(chromium, [f"--window-size={width},900", "--dump-dom", probe.as_uri()])
    finally:
        probe.unlink(missing_ok=True)
    m = re.search(r'<pre id="wmr-cosim-check">(.*?)</pre>', dom, re.S)
    if m is None:
        raise RuntimeError(f"{html}: the page's load event did not fire in {chromium}")
    import html as html_lib

    return json.loads(html_lib.unescape(m.group(1)))


def screenshot(html: str | Path, png: str | Path, chromium: str | None = None, width: int = WIDTH) -> Path:
    """Render the whole of ``html`` (its height measured first) into ``png``; returns ``png``."""
    chromium = chromium or find_chromium()
    if chromium is None:
        raise RuntimeError("no Chromium found (install Debian's chromium)")
    html, png = Path(html).resolve(), Path(png).resolve()
    height = int(check_page(html, chromium, width)["height"]) + 16
    scale = min(1.0, MAX_HEIGHT / height)
    _run(chromium, [f"--window-size={width},{height}", f"--force-device-scale-factor={scale:.4f}",
                    f"--screenshot={png}", html.as_uri()])
    if not png.is_file():
        raise RuntimeError(f"{chromium} wrote no screenshot {png}")
    return png
