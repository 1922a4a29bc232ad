"""The HTML report: self-contained, one section per experiment with outputs."""

from __future__ import annotations

import matplotlib.pyplot as plt

from pipeline.report.html import Section, render, write_report
from stages import report, simulate


def test_report_embeds_figures_and_escapes_text(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    s = Section("A <section>").text("x < y & z").table(["a", "b"], [[1, 2.5]]).figure(fig, "cap")
    html = render("title", [s])
    assert "data:image/png;base64," in html
    assert "x &lt; y &amp; z" in html and "A &lt;section&gt;" in html
    assert "http" not in html  # nothing fetched from the web
    write_report(tmp_path / "r.html", "t", [s])
    assert (tmp_path / "r.html").read_text() == render("t", [s])


def test_report_stage_skips_missing_experiments_and_reports_the_simulator(tmp_path):
    assert report.build(tmp_path) == []
    params = tmp_path / "params.yaml"
    params.write_text(
        "simulate:\n  seed: 3\n  playfields: [default]\n  games_per_playfield: 2\n"
        "  max_game_seconds: 3\n  decision_hz: 50\nsim:\n  dt: 0.001\n"
    )
    simulate.run(params, tmp_path, processes=1, progress=False)
    assert report.main(["--root", str(tmp_path)]) == 0
    html = (tmp_path / report.REPORT_PATH).read_text()
    assert "Simulator: scripted games" in html and html.count("<img") == 1
