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


# -- issue 21: the figures fit the page, the pictures, the provenance line ---------------------


def test_a_figure_wider_than_the_page_is_drawn_at_a_lower_resolution():
    from pipeline.report.html import MAX_FIGURE_PX, figure_jpeg, figure_png, png_size

    fig, ax = plt.subplots(figsize=(20, 3))
    ax.plot([0, 1], [0, 1])
    width, height = png_size(figure_png(fig))
    assert MAX_FIGURE_PX - 5 <= width <= MAX_FIGURE_PX and height < 250
    fig, _ = plt.subplots(figsize=(4, 3))
    assert png_size(figure_png(fig))[0] < 500  # a small figure keeps its resolution
    fig, _ = plt.subplots(figsize=(20, 3))
    assert figure_jpeg(fig)[:3] == b"\xff\xd8\xff"


def test_the_page_puts_provenance_on_top_and_images_within_the_column():
    s = Section("A").text("t")
    page = render("title", [s], provenance="Built now from commit abc")
    assert page.index('class="provenance"') < page.index("<section")
    assert "img { max-width: 100%" in page and '<section id="s0"><h2>A</h2>' in page


def test_the_provenance_line_names_commit_params_date_and_machine(tmp_path):
    import platform
    import re

    params = tmp_path / "params.yaml"
    params.write_text("a: 1\n")
    line = report.provenance(tmp_path, params)
    from pipeline.provenance import file_digest

    assert "commit unknown" in line  # not a git checkout
    assert f"params.yaml sha256 {file_digest(params)}" in line and "dvc.lock sha256 n/a" in line
    assert re.search(r"Built \d{4}-\d\d-\d\d \d\d:\d\d UTC", line)
    assert platform.machine() in line and "CPUs" in line
    here = report.provenance(_root(), params)
    assert re.search(r"commit [0-9a-f]{7,}", here)


def _root():
    from pathlib import Path

    return Path(__file__).resolve().parents[1]


def test_the_latency_histogram_has_a_log_axis_and_marks_p50_and_p99():
    import numpy as np

    from pipeline.report.evaluation import latency_figure

    lat = np.concatenate([np.full(500, 60.0), np.geomspace(60, 4000, 20)])
    fig, q = latency_figure(lat)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and q["p50"] == 60.0
    labels = [line.get_label() for line in ax.get_lines()]
    assert any(x.startswith("p50") for x in labels) and any(x.startswith("p99") for x in labels)
    plt.close(fig)


def test_rl_curves_draw_the_training_return_and_the_spread_over_seeds():
    from matplotlib.collections import PolyCollection
    from reportdata import rl_results

    from pipeline.report.rl import _curve_figure, _moves, run_groups
    from pipeline.rl.findings import flatten

    jobs = rl_results(seeds=(1, 2, 3))["jobs"]
    runs = [r for r in flatten(jobs) if r["agent"] == "features_none"]
    assert list(run_groups(runs)) == ["features_none"]
    fig = _curve_figure(runs, "t")
    train, evaluation, hits = fig.axes[:3]
    assert "training-episode return" in train.get_ylabel()
    assert any(isinstance(c, PolyCollection) for c in train.collections)  # the seed band
    assert any(isinstance(c, PolyCollection) for c in evaluation.collections)
    assert hits.get_ylim()[0] == 0.0  # no negative hits on a flat-zero curve
    assert "3 seeds" in train.get_legend().get_texts()[0].get_text()
    plt.close(fig)
    text = _moves(runs)
    assert "features_none -" in text and "none of their evaluation games" in text


def test_the_shot_picture_draws_one_shot_per_start_with_its_line_and_the_targets():
    from reportdata import labelled_tables

    from pipeline.playfield import load_playfield
    from pipeline.report.pictures import pick_shots, shots_figure

    shots, tracks = labelled_tables()
    shots.loc[0, "flags"] = "too_few_launch_points"
    chosen = pick_shots(shots)
    assert list(chosen.start) == ["cradled", "ramp_middle"] and 0 not in set(chosen.shot_id)
    pf = load_playfield("default")
    fig = shots_figure(pf, chosen, tracks)
    assert len([a for a in fig.axes if a.get_title()]) == 2
    texts = {t.get_text() for a in fig.axes for t in a.texts}
    assert set(pf.targets) <= texts
    assert "x = " in fig.axes[0].get_title()
    plt.close(fig)


def test_the_tuning_history_clips_diverged_trials_to_the_top_edge():
    from pipeline.report.pictures import clip_top, tuning_figure

    studies = {"svr": {"history": [1e5, 0.2, 0.1, 0.1, 0.05, 60.0]}, "mlp": {"history": [0.3]}}
    assert clip_top([1e5, 0.2, 0.1, 0.1, 0.05, 60.0]) < 2
    fig = tuning_figure(studies)
    svr = fig.axes[0]
    assert svr.get_ylim()[1] < 2 and "5 distinct values" in svr.get_title()
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "beyond the axis" in labels and "best so far" in labels
    plt.close(fig)


def test_the_charuco_picture_finds_every_corner_of_the_real_photo():
    from pathlib import Path

    import cv2

    from pipeline.camera.charuco import BoardSpec
    from pipeline.report.pictures import charuco_figure, charuco_panel

    photo = Path(__file__).parent / "data/charuco-opencv-tutorial/img_00.jpg"
    panel = charuco_panel("img_00", cv2.imread(str(photo), cv2.IMREAD_GRAYSCALE), BoardSpec())
    assert len(panel["ids"]) == 24 and len(panel["markers"]) == 17
    fig = charuco_figure([panel])
    assert "24 of 24 corners" in fig.axes[0].get_title()
    plt.close(fig)
