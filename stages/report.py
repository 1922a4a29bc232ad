"""dvc stage ``report``: the HTML report, one section per experiment whose outputs exist.

Reads the stage outputs named in ``dvc.yaml`` (the datasets and ``reports/details/*.json``) and
writes ``reports/index.html``, a single self-contained file (figures embedded) to open in any
browser. The curves ``dvc plots`` draws are written by the stages that make them
(``reports/plots/<stage>/``). Each section builder takes the repository root and returns a
:class:`~pipeline.report.html.Section`, or None when its experiment has not produced outputs
(so a partial pipeline still gets a report). The first section shows what the system sees,
drawn here from the stages' outputs (:mod:`pipeline.report.pictures`): a camera frame tracked
by the loop's tracker, a ChArUco view with its corners, a collected shot per start with its
launch line; a line under the title says which commit, params, date and machine made it.
"""

from __future__ import annotations

import inspect
import os
import platform
import sys
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from pipeline.io import read_json, read_parquet
from pipeline.profile import load_profile
from pipeline.provenance import file_digest, git_commit
from pipeline.report import pictures
from pipeline.report.evaluation import evaluation_section
from pipeline.report.html import Section, write_report
from pipeline.report.rehearsal import rehearsal_section
from pipeline.report.rl import rl_section
from pipeline.report.shots import pca_section
from pipeline.report.tracking import tracking_section
from stages import calibrate, simulate
from stages._outputs import details_path

REPORT_PATH = Path("reports/index.html")
TITLE = "pinball-lab report"
BACKGROUND_MODEL = Path("datasets/background/model.npz")  # stage background
RIM_BIAS = Path("datasets/tracking/rim_bias.json")  # stage tracking
CAMERA_MODEL = Path("datasets/calibration/camera.yaml")  # stage calibrate
LABEL_SHOTS = Path("datasets/labels/shots.parquet")  # stage label
LABEL_TRACKS = Path("datasets/labels/tracks.parquet")
#: Real photos of the same board (OpenCV's tutorial set, vendored for the tests).
REAL_CHARUCO = Path("tests/data/charuco-opencv-tutorial/img_00.jpg")


def simulator_section(root: Path) -> Section | None:
    """Scripted games on every playfield: scores, game lengths, target hits."""
    metrics_path, events_path = root / simulate.DETAILS_PATH, root / simulate.EVENTS_PATH
    if not metrics_path.is_file() or not events_path.is_file():
        return None
    m = read_json(metrics_path, "simulate stage's details", dict)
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
    df = read_parquet(events_path, "event table")
    fig, axes = plt.subplots(1, len(m), figsize=(min(5.5 * len(m), pictures.WIDTH_IN), 3.4),
                             squeeze=False, layout="constrained")  # fmt: skip
    for ax, name in zip(axes[0], m, strict=True):
        games = df[df.playfield == name]
        for game, every in games.groupby("game"):
            g = every[every.kind == "score"]
            if len(g):
                ax.step(g.t, g.value.cumsum(), where="post", label=f"game {game}")
            else:  # a game that scored nothing is a line at 0 over its length, not missing
                ax.step([0.0, every.t.max()], [0, 0], where="post", label=f"game {game} (0)")
        ax.set(title=name, xlabel="simulated time (s)", ylabel="score")
        ax.legend(fontsize=8)
    s.figure(fig, "Score over each scripted game.")
    return s


def calibration_section(root: Path) -> Section | None:
    """The camera calibration: views, RMS, per-view errors, recovered intrinsics."""
    path = root / calibrate.DETAILS_PATH
    if not path.is_file():
        return None
    m = read_json(path, "calibrate stage's details", dict)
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
    summary_path = root / details_path("tracking")
    frames_path = root / "datasets/tracking/frames.parquet"
    if not summary_path.is_file() or not frames_path.is_file():
        return None
    frames = read_parquet(frames_path, "tracking frame table")
    return tracking_section(read_json(summary_path, "tracking stage's details", dict), frames)


def pictures_section(root: Path, params: Path) -> Section | None:
    """What the system sees: a tracked camera frame, a ChArUco view with its corners, a
    collected shot per start on the playfield; None when no stage has made their inputs (or
    there is no params file to say how the camera and the loop were set)."""
    if not params.is_file():
        return None
    s = Section("What the system sees")
    _camera_pictures(s, root, params)
    _charuco_picture(s, root, params)
    _shot_picture(s, root, params)
    return s if s.items else None


def _camera_pictures(s: Section, root: Path, params: Path) -> None:
    """A frame of the synthetic camera tracked by the loop's tracker, and close-ups."""
    from pipeline.camera.synthetic import camera_params
    from pipeline.params import load_section
    from pipeline.vision.background import BackgroundParams, load_background
    from pipeline.vision.rim_bias import RimBias

    if not (root / BACKGROUND_MODEL).is_file():
        return
    profile = load_profile(params)
    cam = camera_params(params, profile.camera_hz)
    seed = load_section(params, "background", BackgroundParams).seed
    ps = profile.perception
    rim = None
    if ps.rim_bias.correct and (root / RIM_BIAS).is_file():
        rim = RimBias.load(root / RIM_BIAS)
    frames = pictures.track_frames(profile, cam, seed, load_background(root / BACKGROUND_MODEL),
                                   rim)  # fmt: skip
    if not frames:
        s.text(f"The tracker found the ball in none of the first {pictures.MAX_FRAMES} frames "
               "of the scripted game: no camera frame to show.")  # fmt: skip
        return
    first = frames[0]
    errs = [
        f"frame {f.index} {np.hypot(f.uv[0] - f.truth_uv[0], f.uv[1] - f.truth_uv[1]):.2f} px"
        for f in frames
        if f.truth_uv is not None
    ]
    rim_text = "with the rim-bias correction the tracking stage measured" if rim else (
        "without a rim-bias correction")  # fmt: skip
    s.text(
        f"The synthetic overhead camera (params.yaml camera: {cam.width}x{cam.height} at "
        f"{cam.fps:g} Hz, lamps of background.seed {seed}) films a scripted game on "
        f"'{profile.playfield}' (seed {pictures.PLAY_SEED}); the loop's tracker "
        f"(loop.perception, built by pipeline.vision.build.build_tracker, GI compensation "
        f"{'on' if ps.gi_compensation else 'off'}, {rim_text}) tracks it on the background "
        "stage's model. Shown: the first frame in which it found the ball in its search "
        "square with a bat raised, and the next one it found in the smaller window the "
        "ball's velocity predicts. Centre error against the renderer's truth: "
        f"{', '.join(errs) or 'n/a'}."
    )
    s.figure(
        pictures.frame_figure(first, frames),
        f"Camera frame {first.index} with the tracker's own debug drawing "
        "(pipeline.vision.debug): the fixed mask's outline (light grey), the bat zones with "
        "the state read from the pixels (green: up, grey: down), the search square (blue), "
        "the blobs found (red outlines), the ball's centre (yellow cross) and, top left, its "
        "centre in pixels and on the playfield (m). The dashed square is the close-up below.",
        photo=True,
    )
    s.figure(
        pictures.closeup_figure(frames),
        "Close-ups around the ball (pixel coordinates of the full frame): the tracker's "
        "drawing as above with the true ball where the renderer drew it (dashed white "
        "circle); right, the binary image of the "
        "last frame's search window after the fixed, dynamic and bat masks (white: "
        "foreground, black elsewhere).",
        photo=True,
    )


def _charuco_picture(s: Section, root: Path, params: Path) -> None:
    """The calibrate stage's hardest view and a real photo of the board, with the corners."""
    import cv2

    from pipeline.camera.calibrate import load_images
    from pipeline.camera.charuco import BoardSpec
    from pipeline.camera.model import CameraModel
    from pipeline.camera.views import board_views

    details_path = root / calibrate.DETAILS_PATH
    if not details_path.is_file():
        return
    details = read_json(details_path, "calibrate stage's details", dict)
    p = calibrate.load_params(params)
    if p.source == "synthetic":
        c = p.synthetic_camera
        truth = CameraModel(c.width, c.height, [[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1]],
                            c.distortion)  # fmt: skip
        views = dict(board_views(p.board, truth, p.views, p.seed))
        where = f"rendered by the calibrate stage (calibrate.seed {p.seed})"
    else:
        folder = Path(p.source) if Path(p.source).is_absolute() else root / p.source
        views = dict(load_images(folder))
        where = f"from {p.source}"
    errors = details.get("per_view_error_px", {})
    name = max((n for n in errors if n in views), key=errors.get, default=next(iter(views)))
    model = CameraModel.load(root / CAMERA_MODEL) if (root / CAMERA_MODEL).is_file() else None
    panels = [pictures.charuco_panel(name, views[name], p.board, model)]
    real = root / REAL_CHARUCO
    photo = ""
    if real.is_file() and (p.source == "synthetic" or real.parent.resolve() != folder.resolve()):
        panels.append(pictures.charuco_panel(
            real.name, cv2.imread(str(real), cv2.IMREAD_GRAYSCALE), BoardSpec()))  # fmt: skip
        photo = (
            f"; right, a real photo of the same board ({REAL_CHARUCO.parent}, OpenCV's "
            "tutorial set, 5x7 squares, DICT_6X6_250), detected the same way"
        )
    err = errors.get(name)
    s.figure(
        pictures.charuco_figure(panels),
        f"ChArUco detection (pipeline.camera.charuco.detect). Left, the view {where} with the "
        "largest reprojection error after calibration"
        + (f" ({err:.3f} px RMS)" if err is not None else "")
        + ", detected again through the calibrated lens model as the calibration's second "
        f"pass does{photo}. Blue: the ArUco markers found; yellow rings: the ChArUco corners "
        "(the chessboard's inner corners) with their ids.",
        photo=True,
    )


def _shot_picture(s: Section, root: Path, params: Path) -> None:
    """One collected shot per start on the playfield, its launch line and the targets."""
    from pipeline.playfield import load_playfield

    if not (root / LABEL_SHOTS).is_file() or not (root / LABEL_TRACKS).is_file():
        return
    profile = load_profile(params)
    shots = read_parquet(root / LABEL_SHOTS, "labelled shot table")
    tracks = read_parquet(root / LABEL_TRACKS, "labelled track table")
    chosen = pictures.pick_shots(shots)
    if chosen.empty:
        return
    pf = load_playfield(profile.playfield)
    j = profile.judging
    s.figure(
        pictures.shots_figure(pf, chosen, tracks, flipper=j.flipper),
        f"One collected shot per start on '{pf.name}' (datasets/labels; the typical one: "
        "among the unflagged shots with at least the median number of launch frames, slope "
        "beta1 nearest the median). Grey: the ball's track up to the flip, z_F the Kalman "
        "state at the flip; red dots: the launch frames (loop.judging: from "
        f"{1000 * j.swing_s:g} ms after the flip once the ball is clear of the raised "
        f"{j.flipper} bat, until it leaves the line or slows); red line: their Deming fit "
        f"x = beta1 y + beta0 (eq 5.5, delta {j.delta:g}), carried on to the targets A-D "
        "(green); dotted: the ball after the launch. Axes in metres, playfield frame.",
    )


SECTIONS: list[Callable[..., Section | None]] = [
    pictures_section,
    evaluation_section,
    rehearsal_section,
    pca_section,
    tracking_report,
    calibration_section,
    simulator_section,
    rl_section,
]


def build(root: Path, params: Path | None = None) -> list[Section]:
    """Every section whose experiment has outputs under ``root``; the pictures read the
    params file ``params`` (default: ``root/params.yaml``)."""
    params = Path(params) if params is not None else root / "params.yaml"
    return [s for s in (_section(make, root, params) for make in SECTIONS) if s is not None]


def _section(make: Callable[..., Section | None], root: Path, params: Path) -> Section | None:
    """``make(root)`` (or ``make(root, params)`` for a builder that takes the params file);
    inputs that are there but not what their stage writes (an old or a damaged file) are a
    ValueError naming the section, not a traceback half-way through."""
    try:
        if "params" in inspect.signature(make).parameters:
            return make(root, params)
        return make(root)
    except (KeyError, TypeError, IndexError, AttributeError) as e:
        name = make.__name__.removesuffix("_section").removesuffix("_report")
        raise ValueError(
            f"the {name} section: its inputs under {root} are not what their stage writes "
            f"({type(e).__name__}: {e}); run that stage again"
        ) from None


def provenance(root: Path, params: Path) -> str:
    """The report's first line: the commit (and whether the checkout had uncommitted
    changes), the params file's and dvc.lock's digests, the date and the machine."""
    commit = git_commit(root)
    if commit.endswith("-dirty"):
        commit = f"{commit.removesuffix('-dirty')} with uncommitted changes (dirty)"
    lock = file_digest(root / "dvc.lock")
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    machine = (
        f"{platform.node() or 'unknown host'} ({platform.system()} {platform.release()}, "
        f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()})"
    )
    return (
        f"Built {now} from commit {commit}; {params.name} sha256 {file_digest(params) or 'n/a'}"
        f", dvc.lock sha256 {lock or 'n/a'}; on {machine}."
    )


def run(root: Path, params: Path | None = None) -> Path:
    """Write the report of everything under ``root``; returns its path."""
    params = Path(params) if params is not None else root / "params.yaml"
    sections = build(root, params)
    write_report(root / REPORT_PATH, TITLE, sections, provenance(root, params))
    print(f"report: {len(sections)} section(s) -> {root / REPORT_PATH}")
    return root / REPORT_PATH


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.report [--root DIR]`` (it reads everything under the
    root, its params.yaml included)."""
    from stages._cli import stage_main

    return stage_main(
        "report", __doc__, argv, lambda a: run(a.root), lambda _: None, params=False,
        reads_root=True,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
