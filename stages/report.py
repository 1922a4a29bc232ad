"""dvc stage ``report``: the HTML report, one section per experiment whose outputs exist.

Reads the stage outputs named in ``dvc.yaml`` and writes ``reports/index.html``, a single
self-contained file (figures embedded) to open in any browser. Each section builder takes
the repository root and returns a :class:`~pipeline.report.html.Section`, or None when its
experiment has not produced outputs (so a partial pipeline still gets a report).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import pyarrow.parquet as pq

from pipeline.report.evaluation import evaluation_section
from pipeline.report.html import Section, write_report
from pipeline.report.rehearsal import rehearsal_section
from pipeline.report.rl import rl_section
from pipeline.report.shots import pca_section
from pipeline.report.tracking import tracking_section
from stages import calibrate, simulate

REPORT_PATH = Path("reports/index.html")
TITLE = "pinball-lab report"


def simulator_section(root: Path) -> Section | None:
    """Scripted games on every playfield: scores, game lengths, target hits."""
    metrics_path, events_path = root / simulate.METRICS_PATH, root / simulate.EVENTS_PATH
    if not metrics_path.is_file() or not events_path.is_file():
        return None
    m = json.loads(metrics_path.read_text())
    s = Section("Simulator: scripted games")
    s.text(
        "A scripted player (auto plunge, flip when the ball comes down onto a flipper) plays "
        "whole games on every playfield of params.yaml's simulate section. It is a baseline "
        "of what the table does, not a good player."
    )
    targets = sorted({t for v in m.values() for t in v["target_hits"]})
    rows = [
        [name, v["games"], v["mean_score"], v["mean_game_s"], v["drains"], v["flips"]]
        + [v["target_hits"].get(t, 0) for t in targets]
        for name, v in m.items()
    ]
    s.table(
        ["playfield", "games", "mean score", "mean game (s)", "drains", "flips"]
        + [f"hits {t}" for t in targets],
        rows,
    )
    df = pq.read_table(events_path).to_pandas()
    fig, axes = plt.subplots(1, len(m), figsize=(5.5 * len(m), 3.4), squeeze=False)
    for ax, name in zip(axes[0], m, strict=True):
        mine = df[(df.playfield == name) & (df.kind == "score")]
        for game, g in mine.groupby("game"):
            ax.step(g.t, g.value.cumsum(), where="post", label=f"game {game}")
        ax.set(title=name, xlabel="simulated time (s)", ylabel="score")
        ax.legend(fontsize=8)
    s.figure(fig, "Score over each scripted game.")
    return s


def calibration_section(root: Path) -> Section | None:
    """The camera calibration: views, RMS, per-view errors, recovered intrinsics."""
    path = root / calibrate.METRICS_PATH
    if not path.is_file():
        return None
    m = json.loads(path.read_text())
    s = Section("Camera calibration (ChArUco)")
    s.text(
        f"Source: {m['source']}. {m['views_used']} of {m['views']} views used; RMS "
        f"reprojection error {m['rms_px']:.3f} px (first detection pass "
        f"{m['first_pass_rms_px']:.3f} px). The camera model is "
        "datasets/calibration/camera.yaml, in OpenCV's format."
    )
    rows = [[v, m["corners_per_view"][v], e] for v, e in m["per_view_error_px"].items()]
    s.table(["view", "corners", "error (px)"], rows)
    if "intrinsics_error" in m:
        s.table(["intrinsic", "recovered", "error vs truth"],
                [[k, m[k], f"{v:+.3%}"] for k, v in m["intrinsics_error"].items()])  # fmt: skip
    return s


def tracking_report(root: Path) -> Section | None:
    """The tracking evaluation (stage ``tracking``): ours and the peers on the same frames."""
    summary_path = root / "reports/tracking.json"
    frames_path = root / "datasets/tracking/frames.parquet"
    if not summary_path.is_file() or not frames_path.is_file():
        return None
    frames = pq.read_table(frames_path).to_pandas()
    return tracking_section(json.loads(summary_path.read_text()), frames)


SECTIONS: list[Callable[[Path], Section | None]] = [
    evaluation_section,
    rehearsal_section,
    pca_section,
    tracking_report,
    calibration_section,
    simulator_section,
    rl_section,
]


PLOTS_DIR = Path("reports/plots")


def write_plots(root: Path) -> list[Path]:
    """The data behind the report's main figures as CSV, for ``dvc plots show`` / ``diff``:
    every evaluated shot's error and the hit rate versus training-set size."""
    import pandas as pd

    from pipeline.io import atomic_write
    from pipeline.report.evaluation import METRICS, SHOTS

    written = []
    if (root / SHOTS).is_file():
        cols = ["trial", "model", "controller", "target", "start", "error_in", "hit"]
        df = pd.read_parquet(root / SHOTS, columns=cols)
        df.insert(0, "shot", range(len(df)))
        path = root / PLOTS_DIR / "errors.csv"
        atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
        written.append(path)
    if (root / METRICS).is_file():
        sizes = json.loads((root / METRICS).read_text()).get("train_size", {})
        rows = [{"train_shots": int(n), "hit_rate": v["hit_rate"]} for n, v in sizes.items()]
        df = pd.DataFrame(rows, columns=["train_shots", "hit_rate"])
        path = root / PLOTS_DIR / "hit_rate_vs_train_size.csv"
        atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
        written.append(path)
    return written


def build(root: Path) -> list[Section]:
    """Every section whose experiment has outputs under ``root``."""
    return [s for s in (make(root) for make in SECTIONS) if s is not None]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="stages.report", description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("."), help="repository root")
    args = ap.parse_args(argv)
    sections = build(args.root)
    write_report(args.root / REPORT_PATH, TITLE, sections)
    for path in write_plots(args.root):
        print(f"plot data -> {path}")
    print(f"report: {len(sections)} section(s) -> {args.root / REPORT_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
