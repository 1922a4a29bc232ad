"""DVC plots that render offline (issue 21): the curves declared in dvc.yaml and the page
``dvc plots show`` writes with the project's template (.dvc/plots/offline.html), which
inlines vega, vega-lite and vega-embed instead of loading them from a CDN."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from configobj import ConfigObj

from pipeline.report.offline_plots import (
    LOG_TEMPLATES,
    PACKAGES,
    PLACEHOLDERS,
    TEMPLATE,
    log_y_template,
    versions,
)

ROOT = Path(__file__).resolve().parents[1]
MAX_TEMPLATE_BYTES = 1_500_000
#: The curves issue 21 asks for, by the files their data come from.
EXPECTED_SOURCES = [
    "reports/plots/rl_features/",  # RL learning curves (return, hits, training episodes)
    "reports/plots/rl_image/",
    "reports/plots/rl_modular/",
    "reports/plots/rl_peer/",
    "reports/plots/train/mlp_curves.csv",  # MLP training curves
    "reports/plots/tune/",  # optuna optimisation history
    "reports/plots/evaluate/train_size.csv",  # hit rate vs training-set size
    "reports/plots/tracking/",  # tracking error vs ball speed
]
SCRIPT_SRC = re.compile(r"<script[^>]*\bsrc\s*=", re.I)
REMOTE = re.compile(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", re.I)


def _declared() -> list[dict]:
    """dvc.yaml's top-level plots: [{id, x, y: {file: [fields]}, template}]."""
    out = []
    for entry in yaml.safe_load((ROOT / "dvc.yaml").read_text())["plots"]:
        (pid, props), = entry.items()  # fmt: skip
        ys = {f: [v] if isinstance(v, str) else list(v) for f, v in props["y"].items()}
        out.append({"id": pid, "x": props["x"], "y": ys, "template": props.get("template")})
    return out


def test_the_declared_plots_cover_the_curves_people_compare():
    plots = _declared()
    files = {f for p in plots for f in p["y"]}
    for source in EXPECTED_SOURCES:
        assert any(f.startswith(source) for f in files), source
    ids = {p["id"] for p in plots}
    for stage in ("rl_features", "rl_image", "rl_modular", "rl_peer"):
        assert {f"{stage}_eval_return", f"{stage}_eval_hits", f"{stage}_train_return"} <= ids
    # Every plot file is a stage output that git tracks (dvc.yaml: cache false; not ignored).
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    outs = {}
    for stage in dvc["stages"].values():
        for out in stage.get("outs", []):
            name, flags = (out, {}) if isinstance(out, str) else next(iter(out.items()))
            outs[name] = flags
    for f in files:
        owner = [o for o in outs if f == o or f.startswith(o.rstrip("/") + "/")]
        assert owner and outs[owner[0]].get("cache") is False, f
    ignored = subprocess.run(["git", "-C", str(ROOT), "check-ignore", *sorted(files)],
                             capture_output=True, text=True).stdout  # fmt: skip
    assert ignored == "", ignored


def test_the_template_inlines_vega_and_is_the_projects_default():
    path = ROOT / TEMPLATE
    text = path.read_text(encoding="utf-8")
    assert path.stat().st_size < MAX_TEMPLATE_BYTES
    assert "{plot_divs}" in text and "{scripts}" not in text  # DVC adds no CDN scripts
    assert not SCRIPT_SRC.search(text) and not REMOTE.search(text)
    got = versions(text)
    assert set(got) == set(PACKAGES)
    assert got["vega"].startswith("5.") and got["vega-lite"].startswith("5.")
    assert got["vega-embed"].startswith("6.")
    assert "BSD" in text and "University of Washington Interactive Data Lab" in text
    # The UMD builds define the globals DVC's plot divs call.
    for glob in ("vega", "vegaLite", "vegaEmbed"):
        assert f".{glob}=" in text or f".{glob} =" in text, glob
    cfg = ConfigObj(str(ROOT / ".dvc/config"))
    assert (ROOT / ".dvc" / cfg["plots"]["html_template"]).resolve() == path.resolve()
    readme = (path.parent / "README.md").read_text()
    assert all(f"| {name} | {v} |" in readme for name, v in got.items())
    for p in PLACEHOLDERS:
        assert text.count(p) == (1 if p in ("{plot_divs}", "{refresh_tag}") else 0), p


def test_the_log_axis_templates_are_dvcs_own_with_a_log_y_scale():
    import json

    for name, base in LOG_TEMPLATES.items():
        committed = json.loads((ROOT / ".dvc/plots" / f"{name}.json").read_text())
        assert committed == log_y_template(base), f"rebuild {name}: see .dvc/plots/README.md"
        assert '"type": "log"' in json.dumps(committed)
    used = {p["template"] for p in _declared()}
    assert set(LOG_TEMPLATES) <= used


def _fake_repo(dest: Path) -> Path:
    """A git + DVC repository with this project's dvc.yaml, .dvc/config and templates, and
    small made-up data in every declared plot file."""
    dest.mkdir(parents=True)
    shutil.copy2(ROOT / "dvc.yaml", dest / "dvc.yaml")
    shutil.copytree(ROOT / ".dvc/plots", dest / ".dvc/plots")
    shutil.copy2(ROOT / ".dvc/config", dest / ".dvc/config")
    rng = np.random.default_rng(0)
    columns: dict[str, set[str]] = {}
    for p in _declared():
        for f, fields in p["y"].items():
            columns.setdefault(f, set()).update([p["x"], *fields])
    for f, cols in columns.items():
        path = dest / f
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = sorted(cols)
        rows = [",".join(cols)]
        rows += [",".join(f"{(i + 1) * (0.5 + rng.random()):.4g}" for _ in cols) for i in range(6)]
        path.write_text("\n".join(rows) + "\n")
    subprocess.run(["git", "init", "-q", str(dest)], check=True)
    return dest


def _env() -> dict:
    venv = Path(sys.executable).parent
    path = f"{venv}{os.pathsep}{os.environ['PATH']}"
    return {**os.environ, "PATH": path, "DVC_NO_ANALYTICS": "1"}


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    """The page ``dvc plots show`` writes for the fake repository."""
    repo = _fake_repo(tmp_path_factory.mktemp("plots") / "repo")
    proc = subprocess.run(["dvc", "plots", "show", "-o", "out"], cwd=repo, env=_env(),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "failed" not in (proc.stdout + proc.stderr).lower(), proc.stdout + proc.stderr
    return repo / "out/index.html"


def test_dvc_plots_show_writes_a_page_that_needs_no_network(page):
    html = page.read_text(encoding="utf-8")
    assert not SCRIPT_SRC.search(html), SCRIPT_SRC.search(html)
    assert "cdn.jsdelivr" not in html and not REMOTE.search(html)
    assert "<script>/* vega 5." in html and "<script>/* vega-embed 6." in html
    assert html.count("vegaEmbed('#") == len(_declared())


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if found := shutil.which(name):
            return found
    pytest.fail("no chromium on PATH: `make debs` installs it (Debian package chromium)")


@pytest.mark.slow
def test_the_page_renders_every_plot_in_headless_chromium_offline(page, tmp_path):
    """Every plot div becomes a drawn chart with no network: an unreachable proxy makes any
    http(s) request fail, so a chart that needed the CDN would stay empty."""
    from PIL import Image

    flags = [
        _chromium(), "--headless", "--no-sandbox", "--disable-gpu",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
        "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
        "--virtual-time-budget=15000", "--window-size=1400,7000",
    ]  # fmt: skip
    url = page.resolve().as_uri()
    dom = subprocess.run([*flags, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert dom.returncode == 0, dom.stderr[-2000:]
    # vega-embed replaces each div's content with the chart it drew (a canvas of marks).
    drawn = re.findall(r'<canvas[^>]*class="marks"', dom.stdout)
    assert len(drawn) == len(_declared()), (len(drawn), dom.stdout[-2000:])
    shot = tmp_path / "plots.png"
    proc = subprocess.run([*flags, f"--screenshot={shot}", url], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    # Lines in DVC's first colour (#945dd6) and axes/text: not a blank page.
    purple = (np.abs(img - [148, 93, 214]).sum(axis=2) < 60).sum()
    ink = (img.sum(axis=2) < 600).mean()
    assert purple > 2000 and ink > 0.01, (purple, ink, shot)
