"""The report in a real browser (issue 21): headless Chromium at 1280 px wide lays the page out
and a script measures it. No figure may be wider than the page or make it scroll sideways, no
section may be empty, every picture must load, and the provenance line must come first. A
full-page screenshot goes to ``reports/screenshots/`` (git-ignored) for a person to look at.

Two pages: the report of this checkout's stage outputs (when ``dvc repro`` has made them: the
page people look at), and the report of a fresh clone's cheap stages (always).
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from pipeline.report.html import MAX_FIGURE_PX, write_report
from stages import report

ROOT = Path(__file__).resolve().parents[1]
SCREENSHOTS = ROOT / "reports/screenshots"
WIDTH = 1280
#: Written into the page copy the browser loads: once everything has loaded, the layout as
#: JSON in a <pre id="layout-measure"> that --dump-dom then prints.
MEASURE_JS = """
window.addEventListener('load', () => {
  const doc = document.documentElement;
  const box = (e) => { const r = e.getBoundingClientRect();
    return {left: r.left, right: r.right, width: r.width, height: r.height,
            top: r.top + window.scrollY}; };
  const prov = document.querySelector('p.provenance');
  const out = {
    innerWidth: window.innerWidth, clientWidth: doc.clientWidth, scrollWidth: doc.scrollWidth,
    scrollHeight: doc.scrollHeight, body: box(document.body),
    provenance: prov ? {text: prov.textContent, ...box(prov)} : null,
    images: [...document.images].map(i => ({alt: i.alt.slice(0, 60), natural: i.naturalWidth,
      complete: i.complete, ...box(i)})),
    tables: [...document.querySelectorAll('table')].map(t => ({...box(t),
      box: box(t.parentElement), head: t.rows[0].innerText.slice(0, 40)})),
    sections: [...document.querySelectorAll('section')].map(s => ({id: s.id,
      title: (s.querySelector('h2') || {}).textContent || '',
      items: [...s.children].filter(c => c.tagName !== 'H2' && c.innerText.trim().length
        + c.querySelectorAll('img').length > 0).length,
      images: s.querySelectorAll('img').length, ...box(s)})),
  };
  const pre = document.createElement('pre');
  pre.id = 'layout-measure';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
"""


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if found := shutil.which(name):
            return found
    pytest.fail("no chromium on PATH: `make debs` installs it (Debian package chromium)")


def _flags(profile: Path, height: int) -> list[str]:
    """Headless Chromium with no network (an unreachable proxy), a fresh profile and a
    ``WIDTH`` x ``height`` window."""
    return [
        _chromium(), "--headless", "--no-sandbox", "--disable-gpu",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", f"--user-data-dir={profile}", "--hide-scrollbars",
        "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
        "--virtual-time-budget=15000", f"--window-size={WIDTH},{height}",
    ]  # fmt: skip


def measure(page: Path, tmp: Path) -> dict:
    """The layout of ``page`` in headless Chromium at ``WIDTH`` px (see :data:`MEASURE_JS`)."""
    probe = tmp / "probe.html"
    text = page.read_text(encoding="utf-8")
    probe.write_text(text.replace("</body>", f"<script>{MEASURE_JS}</script></body>"))
    proc = subprocess.run([*_flags(tmp / "profile", 900), "--dump-dom", probe.as_uri()],
                          capture_output=True, text=True, timeout=180)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    found = re.search(r'<pre id="layout-measure">(.*?)</pre>', proc.stdout, re.S)
    assert found, f"the measuring script did not run: {proc.stdout[-1000:]}"
    return json.loads(html.unescape(found.group(1)))


def screenshot(page: Path, out: Path, height: int, tmp: Path) -> Path:
    """A full-page screenshot of ``page``, ``WIDTH`` px wide and ``height`` tall, to ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    height = min(max(height, 600), 32000)
    proc = subprocess.run([*_flags(tmp / "profile-shot", height), f"--screenshot={out}",
                           page.resolve().as_uri()], capture_output=True, text=True,
                          timeout=180)  # fmt: skip
    assert proc.returncode == 0 and out.is_file(), proc.stderr[-2000:]
    return out


def layout_problems(m: dict) -> list[str]:
    """What is wrong with the page's layout ``m`` (from :func:`measure`): empty when nothing."""
    bad = []
    page = m["clientWidth"]
    if m["scrollWidth"] > page:
        bad.append(f"the page scrolls sideways: {m['scrollWidth']} px wide in {page}")
    for img in m["images"]:
        if not img["complete"] or img["natural"] == 0:
            bad.append(f"image not loaded: {img['alt']!r}")
        if img["right"] > page + 0.5 or img["width"] > m["body"]["width"] + 0.5:
            bad.append(f"image overflows the page ({img['right']:.0f} > {page}): {img['alt']!r}")
        if img["natural"] > MAX_FIGURE_PX:
            bad.append(f"figure {img['natural']} px wide (> {MAX_FIGURE_PX}): {img['alt']!r}")
    for t in m["tables"]:
        if t["box"]["right"] > page + 0.5:
            bad.append(f"table overflows the page: {t['head']!r}")
    if not m["sections"]:
        bad.append("no section")
    for s in m["sections"]:
        if s["items"] == 0 or s["height"] < 20:
            bad.append(f"section {s['title']!r} is empty")
    prov = m["provenance"]
    if prov is None:
        bad.append("no provenance line")
    elif m["sections"] and prov["top"] > m["sections"][0]["top"]:
        bad.append("the provenance line is not on top")
    return bad


def check_page(page: Path, tmp: Path, shot: Path) -> dict:
    """Measure ``page``, write its screenshot to ``shot``, assert its layout is sound."""
    m = measure(page, tmp)
    screenshot(page, shot, int(m["scrollHeight"]) + 20, tmp)
    assert m["innerWidth"] == WIDTH, m["innerWidth"]
    assert layout_problems(m) == [], layout_problems(m)
    prov = m["provenance"]["text"]
    assert re.search(r"commit \S+", prov) and "params.yaml sha256" in prov and "UTC" in prov
    assert "http" not in page.read_text(encoding="utf-8")  # offline: nothing to fetch
    return m


def _pictures(m: dict) -> int:
    """Images in the 'What the system sees' section."""
    return next((s["images"] for s in m["sections"] if s["title"] == "What the system sees"), 0)


@pytest.mark.slow
def test_the_report_of_this_checkout_fits_a_1280_px_browser(tmp_path):
    if not (ROOT / "datasets/background/model.npz").is_file() or not any(
        (ROOT / "reports/details").glob("*.json")
    ):
        pytest.skip("this checkout has no stage outputs (`make repro` makes them)")
    params = ROOT / "params.yaml"
    page = tmp_path / "index.html"
    write_report(page, report.TITLE, report.build(ROOT, params), report.provenance(ROOT, params))
    m = check_page(page, tmp_path, SCREENSHOTS / "report-1280.png")
    assert _pictures(m) >= 4, m["sections"]
    assert len(m["sections"]) >= 6 and len(m["images"]) >= 15


@pytest.mark.slow
def test_the_report_of_a_fresh_clones_first_stages_fits_a_1280_px_browser(tmp_path):
    from reportdata import fresh_root

    root = fresh_root(tmp_path / "repo")
    page = report.run(root)
    m = check_page(page, tmp_path, SCREENSHOTS / "report-1280-fresh.png")
    titles = [s["title"] for s in m["sections"]]
    assert titles[0] == "What the system sees"
    assert "Model-free learning (thesis chapter 3)" in titles
    assert _pictures(m) >= 4, m["sections"]
