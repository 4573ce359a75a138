"""The HTML report in a real browser: headless Chromium loads it, draws it (the screenshot is
not blank) and logs no JavaScript error. The checks are shown to fail on a page with a
deliberate error and on a blank page."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from groundstation.report import write_report

sys.path.insert(0, str(Path(__file__).parents[1] / "unit"))
from html_flight import html_flight  # noqa: E402

CHROMIUM = next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser",
                                                        "google-chrome")) if p), None)
pytestmark = [pytest.mark.realtime, pytest.mark.alone, pytest.mark.skipif(  # a browser: alone
    CHROMIUM is None, reason="no Chromium binary (Debian: apt-get install -y chromium)")]
# Flags of a closed network: no background connections, no sandbox as root, a fresh profile
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=20000"]
# Injected first into a copy of the page: records uncaught errors, rejected promises and
# console.error, and whether Bokeh reported its document idle (= rendered), into the DOM.
HOOK = """<script>
window.__qb = {errors: [], idle: false};
window.addEventListener('error', e => __qb.errors.push('error: ' + e.message));
window.addEventListener('unhandledrejection', e => __qb.errors.push('rejection: ' + e.reason));
(() => { const err = console.error, info = console.info, log = console.log;
  console.error = (...a) => { __qb.errors.push('console.error: ' + a.join(' ')); err(...a); };
  const seen = (...a) => { if (a.join(' ').includes('document idle')) __qb.idle = true; };
  console.info = (...a) => { seen(...a); info(...a); };
  console.log = (...a) => { seen(...a); log(...a); }; })();
window.addEventListener('load', () => setTimeout(() => {
  const p = document.createElement('pre'); p.id = 'qb-result';
  p.textContent = JSON.stringify(__qb); document.body.appendChild(p); }, 8000));
</script>"""


def _chromium(tmp: Path, url: str, *extra: str) -> subprocess.CompletedProcess[str]:
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    assert CHROMIUM is not None
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", *extra, url],
                          capture_output=True, text=True, timeout=120)


def load_page(page: Path, tmp: Path) -> tuple[list[str], bool, Path]:
    """(JavaScript errors, Bokeh rendered, screenshot PNG) of ``page`` in headless Chromium."""
    hooked = tmp / f"hooked-{page.name}"
    text = page.read_text()
    hooked.write_text(text.replace("<head>", "<head>" + HOOK, 1) if "<head>" in text
                      else HOOK + text)
    dom = _chromium(tmp, hooked.as_uri(), "--dump-dom")
    m = re.search(r'<pre id="qb-result">(.*?)</pre>', dom.stdout, re.S)
    assert m, f"the page never finished loading: {dom.stderr[-2000:]}"
    result = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&")
                        .replace("&lt;", "<").replace("&gt;", ">"))
    # the browser's own log of uncaught errors: a second witness, independent of the hook
    errors = list(result["errors"]) + [
        line for line in dom.stderr.splitlines() if "CONSOLE" in line and "Uncaught" in line]
    shot = tmp / f"{page.stem}.png"
    _chromium(tmp, page.as_uri(), f"--screenshot={shot}", "--window-size=1400,2400")
    return errors, bool(result["idle"]), shot


def drawn(png: Path) -> tuple[int, float]:
    """(distinct colours, share of non-white pixels) of a screenshot."""
    from PIL import Image

    im = Image.open(png).convert("RGB")
    colours: list[tuple[int, Any]] = im.getcolors(maxcolors=1 << 22) or []
    px = im.width * im.height
    white = sum(n for n, c in colours if min(c) >= 250)  # near-white counts as background
    return len(colours), 1.0 - white / px


def test_report_renders_in_chromium_without_errors(tmp_path: Path) -> None:
    log = tmp_path / "f.mcap"
    html_flight(log)
    page = write_report(log, tmp_path / "rep")[-1]
    assert page.name == "report.html"
    errors, idle, shot = load_page(page, tmp_path)
    assert errors == []
    assert idle, "Bokeh never reported its document rendered"
    n_colours, ink = drawn(shot)
    assert n_colours > 200 and ink > 0.10, (n_colours, ink)


def test_the_checks_fail_on_a_broken_page(tmp_path: Path) -> None:
    bad = tmp_path / "bad.html"
    bad.write_text("<html><head></head><body><p>x</p><script>notDefined();</script>"
                   "<script>console.error('boom')</script></body></html>")
    errors, idle, shot = load_page(bad, tmp_path)
    assert any("notDefined" in e for e in errors) and any("boom" in e for e in errors)
    assert not idle
    blank = tmp_path / "blank.html"
    blank.write_text("<html><head></head><body></body></html>")
    errors, idle, shot = load_page(blank, tmp_path)
    assert errors == [] and not idle
    n_colours, ink = drawn(shot)
    assert n_colours < 5 and ink < 0.01  # what the render check above rejects
