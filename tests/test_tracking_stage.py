"""Stages background and tracking on a small camera: outputs, schema, metrics, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.vision.background import GMMBackground, load_background
from pipeline.vision.evaluate import FRAMES_SCHEMA, GOALS
from pipeline.vision.rim_bias import RimBias
from stages import background as background_stage
from stages import tracking as tracking_stage


def _loop() -> dict:
    """The project's loop profile with the small camera's tracker settings and a quick rim
    bias (the tracker and its rim-bias correction are the profile's)."""
    root = Path(__file__).resolve().parents[1]
    loop = yaml.safe_load((root / "params.yaml").read_text())["loop"]
    perception = loop["perception"]
    perception["tracker"].update(kernel=3, acquire_stride=2, min_blob_area=4.0)
    perception["rim_bias"]["samples"] = 100
    return loop


PARAMS = {
    "loop": _loop(),
    "camera": {"width": 512, "height": 285},
    "background": {"seed": 3, "frames": 20},
    "tracking": {
        "seed": 4,
        "duration_s": 1.0,
        "mog2": {"every": 2, "prime_frames": 10, "threads": 1},
        "randomised": {"sessions": 2, "seconds": 1.0, "empty": 12, "empty_span_s": 6.0},
        "progress": False,
    },
}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    root = tmp_path_factory.mktemp("stages")
    (root / "params.yaml").write_text(yaml.safe_dump(PARAMS))
    argv = ["--params", str(root / "params.yaml"), "--root", str(root)]
    assert background_stage.main(argv) == 0
    assert tracking_stage.main(argv) == 0
    return root


def test_background_stage_writes_both_models_and_metrics(workdir):
    gmm = load_background(workdir / background_stage.MODEL_PATH)
    avg = load_background(workdir / background_stage.AVERAGING_PATH)
    assert isinstance(gmm, GMMBackground)
    assert gmm.shape == avg.shape == (285, 512, 3)
    metrics = json.loads((workdir / background_stage.DETAILS_PATH).read_text())
    assert metrics["frames"] == 20 and metrics["width"] == 512
    # With the GI divided out, an empty table is mostly background (noise: a few %).
    assert metrics["empty_frame_foreground_fraction"]["gmm"] < 0.15


def test_tracking_stage_writes_frames_in_the_schema_and_a_summary(workdir):
    table = pq.read_table(workdir / tracking_stage.FRAMES_PATH)
    assert table.schema.remove_metadata().equals(FRAMES_SCHEMA)
    df = table.to_pandas()
    counts = df["method"].value_counts().to_dict()
    assert counts == {"gmm": 50, "averaging": 50, "mog2": 25}
    assert (np.diff(df.loc[df["method"] == "gmm", "t_ns"].to_numpy()) == 20_000_000).all()
    summary = json.loads((workdir / tracking_stage.DETAILS_PATH).read_text())
    assert summary["sequence"]["frames"] == 50
    for name in ("gmm", "averaging", "mog2"):
        m = summary[name]
        assert set(m["goals"]) == set(GOALS)
        assert 0.0 <= m["detection_rate"] <= 1.0 and 0.0 <= m["flipper_accuracy"] <= 1.0
    # Our tracker finds the ball on this small camera too.
    assert summary["gmm"]["detection_rate"] > 0.7
    gmm = df[df["method"] == "gmm"]
    assert gmm["truth_visible"].mean() > 0.9


def test_tracking_stage_measures_the_rim_bias_and_saves_it(workdir):
    summary = json.loads((workdir / tracking_stage.DETAILS_PATH).read_text())
    rim = summary["rim_bias"]
    assert rim["correct"] and rim["samples"] == 100 and rim["used"] >= 20
    saved = RimBias.load(workdir / tracking_stage.RIM_BIAS_PATH)
    assert list(saved.coef) == rim["coef_px"] and list(saved.nadir_uv) == rim["nadir_uv"]


def test_bad_params_name_the_key(tmp_path, capsys):
    params = dict(PARAMS, tracking={"duration_s": -1})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    code = tracking_stage.main(["--params", str(tmp_path / "params.yaml"), "--root", str(tmp_path)])
    assert code == 2
    assert "tracking.duration_s" in capsys.readouterr().err


def test_tracking_without_a_background_says_which_stage_to_run(tmp_path, capsys):
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(PARAMS))
    code = tracking_stage.main(["--params", str(tmp_path / "params.yaml"), "--root", str(tmp_path)])
    assert code == 2
    assert "background" in capsys.readouterr().err


def test_report_section_shows_every_method_beside_the_goals(workdir):
    import pandas as pd

    from pipeline.report.html import render
    from pipeline.report.tracking import tracking_section

    summary = json.loads((workdir / tracking_stage.DETAILS_PATH).read_text())
    frames = pd.read_parquet(workdir / tracking_stage.FRAMES_PATH)
    section = tracking_section(summary, frames)
    page = render("t", [section])
    for text in ("gmm", "averaging", "mog2", "&gt;= 99.5%", "<img"):
        assert text in page
    assert "<th>sequence</th>" not in section.items[1]  # the table has methods only


def test_tracking_stage_scores_randomised_realistic_cameras(workdir):
    r = json.loads((workdir / tracking_stage.DETAILS_PATH).read_text())["randomised"]
    assert [s["session"] for s in r["sessions"]] == [0, 1]
    a, b = (s["camera"] for s in r["sessions"])
    assert a != b and a["exposure_s"] > 0 and a["jpeg_quality"] > 0  # drawn, realistic
    for s in r["sessions"]:
        assert s["visible_frames"] > 0 and 0 < s["recall"] <= 1 and 0 < s["precision"] <= 1
    pooled = r["pooled"]
    assert pooled["visible_frames"] == sum(s["visible_frames"] for s in r["sessions"])
    metrics = json.loads((workdir / tracking_stage.METRICS_PATH).read_text())
    assert metrics["gmm_randomised"]["recall"] == pooled["recall"]
