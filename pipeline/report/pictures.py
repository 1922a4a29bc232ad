"""Pictures of what the system sees, made at report time from the stages' outputs (issue 21).

- :func:`track_frames`: frames of the synthetic overhead camera (params.yaml ``camera:``) on
  the loop's table, tracked by the loop profile's tracker on the background stage's model,
  built the one way every consumer builds it (:func:`pipeline.vision.build.build_tracker`),
  with the tracker's own debug drawing (:mod:`pipeline.vision.debug`) of two of them: the
  first with the ball found in its search square beside a raised bat, and the next one it
  found in the small window its velocity predicts. :func:`frame_figure` shows the whole
  frame, :func:`closeup_figure` the two around the ball with the binary image it searched.
- :func:`charuco_figure`: ChArUco views with the corners :func:`pipeline.camera.charuco.detect`
  finds in them and the markers they are found from.
- :func:`shots_figure`: one collected shot per start on the playfield: its track, the launch
  frames the Deming line (eq 5.5) is fitted to, the line, and the targets.
- :func:`tuning_figure`: each predictor's tuning history (``datasets/tune/studies.json``).

Every function returns a matplotlib figure no wider than the report's page (10.8 in at the
report's 110 dpi); the images themselves are drawn, not the stages' numbers.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Circle, Polygon, Rectangle

from pipeline.camera.charuco import BoardSpec, detect
from pipeline.playfield import Playfield
from pipeline.sim.flipper import bat_polygon

#: The report's figures are this wide (inches): 1188 px at the report's 110 dpi.
WIDTH_IN = 10.8
#: The scripted game the camera frames show (a fixed seed: the same frames on every build).
PLAY_SEED = 23
#: Frames played at most while looking for the frames to show (8 s at 50 Hz).
MAX_FRAMES = 400


@dataclass
class TrackedFrame:
    """One camera frame as the tracker saw it."""

    index: int  # frame of the scripted game
    annotated: np.ndarray  # the tracker's debug drawing, BGR (pipeline.vision.debug)
    mask: np.ndarray | None  # the search region's binary image after the masks (step 10)
    region: tuple[int, int, int, int]  # x, y, w, h of the region searched
    uv: tuple[float, float]  # the ball's centre the tracker found, px
    truth_uv: tuple[float, float] | None  # where the renderer put it, px
    xy: tuple[float, float] | None  # the tracker's centre on the playfield, m
    flippers_up: dict[str, bool]
    radius_px: float  # the ball's radius in the image


def track_frames(
    profile, camera_params, camera_seed: int, model, rim_bias=None, seed: int = PLAY_SEED,
    max_frames: int = MAX_FRAMES,
) -> list[TrackedFrame]:  # fmt: skip
    """Scripted play on ``profile.playfield`` seen by the synthetic camera of
    ``camera_params`` (lamp patterns of ``camera_seed``: the background stage's), tracked by
    the profile's tracker on ``model``; returns up to two frames: the first in which the ball
    was found in a search square with a bat raised, then the next one found in a smaller
    window (the velocity-predicted window of step 9a). Empty when none is found within
    ``max_frames``."""
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.camera.synthetic import SyntheticCamera
    from pipeline.vision.build import build_tracker
    from pipeline.vision.evaluate import play_frames

    camera = SyntheticCamera(profile.playfield, camera_params, seed=camera_seed)
    mapping = PlayfieldMapping.from_pose(camera.model)
    shape = (camera.model.image_height, camera.model.image_width)
    tracker = build_tracker(camera.pf, mapping, shape, model, profile.perception, rim_bias)
    radius = float(tracker.geo.ball_radius_px)
    out: list[TrackedFrame] = []
    frames = play_frames(camera, profile.playfield, seed, max_frames, camera.params.fps)
    with tempfile.TemporaryDirectory(prefix="report-frames-") as tmp:
        folder = Path(tmp)
        for i, frame in enumerate(frames):
            truth = frame.truth
            up = bool(truth is not None and any(truth.flippers_up.values()))
            # The debug drawing (a full-size PNG) only where a frame may be the one we want.
            look = tracker.last_uv is not None and (up or bool(out))
            tracker.debug_dir = folder if look else None
            det = tracker.track(frame)
            if not look:
                continue
            drawn = sorted(folder.glob("*_frame.png"))
            masks = sorted(folder.glob("*_mask.png"))
            want = det.found and det.region is not None
            if want and not out:
                want = any(det.flippers_up.values())
            elif want:
                want = det.region[2] < out[0].region[2] or i > out[0].index + 10
            if want and drawn:
                t_uv = truth.ball_uv if truth is not None and truth.ball_visible else None
                out.append(TrackedFrame(
                    index=i, annotated=cv2.imread(str(drawn[-1]), cv2.IMREAD_COLOR),
                    mask=cv2.imread(str(masks[-1]), cv2.IMREAD_GRAYSCALE) if masks else None,
                    region=tuple(int(v) for v in det.region), uv=tuple(det.uv),
                    truth_uv=None if t_uv is None else tuple(t_uv),
                    xy=None if det.xy is None else tuple(det.xy),
                    flippers_up=dict(det.flippers_up), radius_px=radius,
                ))  # fmt: skip
            for f in (*drawn, *masks):
                f.unlink()
            if len(out) == 2:
                break
    tracker.debug_dir = None
    return out


def _rgb(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def frame_figure(tf: TrackedFrame, closeup: list[TrackedFrame] | None = None):
    """The whole camera frame with the tracker's drawing on it; with ``closeup`` (the frames
    of :func:`closeup_figure`) the close-up's square dashed on it."""
    h, w = tf.annotated.shape[:2]
    fig = plt.figure(figsize=(WIDTH_IN, WIDTH_IN * h / w))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(_rgb(tf.annotated), interpolation="antialiased")
    if closeup:
        x0, x1, y0, y1 = _crop_box(tf, closeup_side(closeup))
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="white", lw=1.2,
                               ls="--"))  # fmt: skip
        ax.text(x0 + 4, y1 - 8, "close-up", color="white", fontsize=8, va="bottom")
    ax.set_axis_off()
    return fig


def closeup_side(frames: list[TrackedFrame]) -> float:
    """The side (px) of the close-up squares: the largest search region and some table."""
    return max(1.25 * max(f.region[2] for f in frames), 14 * frames[0].radius_px)


def _crop_box(tf: TrackedFrame, side: float) -> tuple[int, int, int, int]:
    """A square ``side`` px around the ball's centre, inside the image: x0, x1, y0, y1."""
    h, w = tf.annotated.shape[:2]
    side = int(min(side, w, h))
    x0 = int(np.clip(round(tf.uv[0] - side / 2), 0, w - side))
    y0 = int(np.clip(round(tf.uv[1] - side / 2), 0, h - side))
    return x0, x0 + side, y0, y0 + side


def closeup_figure(frames: list[TrackedFrame]):
    """Around the ball: each frame's drawing (its search region, the bat zones, the ball's
    cross) with the true centre, and the last frame's binary search image."""
    side = closeup_side(frames)
    panels = len(frames) + (frames[-1].mask is not None)
    fig, axes = plt.subplots(1, panels, figsize=(WIDTH_IN, WIDTH_IN / panels + 0.45),
                             squeeze=False, layout="constrained")  # fmt: skip
    axes = axes[0]
    for ax, tf in zip(axes, frames, strict=False):
        x0, x1, y0, y1 = _crop_box(tf, side)
        ax.imshow(_rgb(tf.annotated[y0:y1, x0:x1]), extent=(x0, x1, y1, y0),
                  interpolation="nearest")  # fmt: skip
        if tf.truth_uv is not None:  # the ball where the renderer drew it
            ax.add_patch(Circle(tf.truth_uv, tf.radius_px, fill=False, ec="white", lw=1.3,
                                ls=(0, (3, 2)), label="true ball"))  # fmt: skip
        x, y, rw, rh = tf.region
        kind = "window" if tf is not frames[0] else "search square"
        up = ", ".join(f"{k} {'up' if v else 'down'}" for k, v in sorted(tf.flippers_up.items()))
        ax.set_title(f"frame {tf.index}: {kind} {rw}x{rh} px\n{up}", fontsize=9)
        ax.set_xlabel("u (px)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("v (px)", fontsize=8)
    axes[0].legend(loc="lower left", fontsize=7, framealpha=0.7)
    last = frames[-1]
    if last.mask is not None:
        ax = axes[-1]
        x0, x1, y0, y1 = _crop_box(last, side)
        x, y, rw, rh = last.region
        ax.imshow(np.zeros((y1 - y0, x1 - x0)), cmap="gray", vmin=0, vmax=1,
                  extent=(x0, x1, y1, y0))  # fmt: skip
        mh, mw = last.mask.shape[:2]
        ax.imshow(last.mask, cmap="gray", vmin=0, vmax=255, interpolation="nearest",
                  extent=(x, x + mw, y + mh, y))  # fmt: skip
        ax.add_patch(Rectangle((x, y), rw, rh, fill=False, ec=(0.0, 0.5, 1.0), lw=1.5))
        ax.plot(*last.uv, "+", color="yellow", ms=12, mew=1.5)
        ax.set(xlim=(x0, x1), ylim=(y1, y0))
        ax.set_title(f"frame {last.index}: what the tracker searched\n(foreground white)",
                     fontsize=9)  # fmt: skip
        ax.set_xlabel("u (px)", fontsize=8)
        ax.tick_params(labelsize=7)
    return fig


def charuco_panel(name: str, gray: np.ndarray, spec: BoardSpec, camera=None) -> dict:
    """What :func:`detect` finds in ``gray``: corners (N, 2), ids, the ArUco markers' outlines
    and the board's corner count; with ``camera`` (a CameraModel) it detects again through
    the lens model, as the calibration's second pass does, and keeps the pass with more."""
    board = spec.build()
    corners, ids = detect(gray, board)
    if camera is not None:
        again = detect(gray, board, camera=camera)
        if len(again[1]) >= len(ids):
            corners, ids = again
    detector = cv2.aruco.ArucoDetector(board.getDictionary(), cv2.aruco.DetectorParameters())
    markers, marker_ids, _ = detector.detectMarkers(gray)
    outlines = [np.asarray(m, float).reshape(-1, 2) for m in (markers or ())]
    return {"name": name, "gray": gray, "corners": corners, "ids": ids, "markers": outlines,
            "of": spec.corner_count}  # fmt: skip


def charuco_figure(panels: list[dict]):
    """Each :func:`charuco_panel` as a picture: the view, its markers' outlines (blue) and
    the ChArUco corners found (yellow rings, with their ids)."""
    for p in panels:
        p["crop"] = _board_crop(p)
    ratios = [(p["crop"][1] - p["crop"][0]) / (p["crop"][3] - p["crop"][2]) for p in panels]
    height = (WIDTH_IN - 0.25 * len(panels)) / sum(ratios) + 0.5
    fig, axes = plt.subplots(
        1, len(panels), figsize=(WIDTH_IN, height), squeeze=False,
        gridspec_kw={"width_ratios": ratios}, layout="constrained",
    )  # fmt: skip
    for ax, p in zip(axes[0], panels, strict=True):
        g = p["gray"]
        ax.imshow(g, cmap="gray", vmin=0, vmax=255, interpolation="antialiased")
        x0, x1, y0, y1 = p["crop"]
        ax.set(xlim=(x0, x1), ylim=(y1, y0))
        for quad in p["markers"]:
            ax.add_patch(Polygon(quad, closed=True, fill=False, ec="deepskyblue", lw=0.8))
        c = p["corners"]
        if len(c):
            ax.scatter(c[:, 0], c[:, 1], s=28, facecolors="none", edgecolors="yellow", lw=1.2)
            ax.scatter(c[:, 0], c[:, 1], s=3, color="red", lw=0)
            for (u, v), i in zip(c, p["ids"], strict=True):
                ax.annotate(str(i), (u, v), xytext=(4, -4), textcoords="offset points",
                            fontsize=6, color="yellow", va="top")  # fmt: skip
        x0, x1, y0, y1 = p["crop"]
        part = "" if (x1 - x0, y1 - y0) == g.shape[1::-1] else f", {x1 - x0}x{y1 - y0} of it"
        ax.set_title(f"{p['name']} ({g.shape[1]}x{g.shape[0]} px{part}): {len(c)} of "
                     f"{p['of']} corners, {len(p['markers'])} markers", fontsize=9)  # fmt: skip
        ax.set_axis_off()
    return fig


def _board_crop(p: dict, fill: float = 0.7) -> tuple[int, int, int, int]:
    """The view's part to show (x0, x1, y0, y1): all of it, or where the board covers less
    than ``fill`` of it, the board's box with a margin, at the view's aspect ratio."""
    h, w = p["gray"].shape[:2]
    pts = [*p["markers"], p["corners"].reshape(-1, 2)]
    pts = np.concatenate([q for q in pts if len(q)]) if any(len(q) for q in pts) else None
    if pts is None:
        return 0, w, 0, h
    (u0, v0), (u1, v1) = pts.min(axis=0), pts.max(axis=0)
    bw, bh = (u1 - u0) * 1.3, (v1 - v0) * 1.3
    if bw > fill * w or bh > fill * h:
        return 0, w, 0, h
    bw = max(bw, bh * w / h)
    bh = bw * h / w
    cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
    x0 = int(np.clip(round(cu - bw / 2), 0, w - bw))
    y0 = int(np.clip(round(cv - bh / 2), 0, h - bh))
    return x0, x0 + int(round(bw)), y0, y0 + int(round(bh))


# Shots on the playfield ---------------------------------------------------------------------

#: The starts in the order the panels show them (others follow, sorted).
START_ORDER = ("cradled", "ramp_lower", "ramp_middle", "ramp_upper")


def pick_shots(shots: pd.DataFrame) -> pd.DataFrame:
    """One labelled shot per start: among the unflagged shots with a launch line and at
    least the start's median number of launch frames, the one whose slope beta1 is nearest
    the start's median (a typical shot, not the best one)."""
    ok = shots[(shots["flags"].fillna("") == "") & np.isfinite(shots["beta1"])
               & np.isfinite(shots["beta0"])]  # fmt: skip
    rows = []
    starts = [s for s in START_ORDER if s in set(ok["start"])]
    starts += sorted(set(ok["start"]) - set(starts))
    for start in starts:
        g = ok[ok["start"] == start]
        g = g[g["launch_points"] >= g["launch_points"].median()]
        k = (g["beta1"] - g["beta1"].median()).abs().idxmin()
        rows.append(g.loc[k])
    return pd.DataFrame(rows)


def _polyline(ax, points, **kw) -> None:
    p = np.asarray(points, float)
    ax.plot(p[:, 0], p[:, 1], solid_capstyle="round", **kw)


def draw_playfield(ax, pf: Playfield, raised: str | None = None) -> None:
    """The table's geometry in the playfield frame (m): walls, slingshots, bumpers, the ramp's
    rails (dashed), the bats (``raised`` one up), the targets (green bars, labelled)."""
    wall = dict(color="0.35", lw=1.4, zorder=1)
    for w in pf.walls:
        pts = list(w.points) + ([w.points[0]] if w.closed else [])
        _polyline(ax, pts, **wall)
    for g in pf.gates:
        _polyline(ax, g.points, color="0.55", lw=1.0, zorder=1)
    for s in pf.slingshots:
        ax.add_patch(Polygon(s.points, closed=True, fc="0.85", ec="0.45", lw=0.8, zorder=1))
    for b in pf.bumpers:
        ax.add_patch(Circle(b.center, b.radius, fc="0.85", ec="0.45", lw=0.8, zorder=1))
    for r in pf.ramps.values():
        for w in r.walls:
            _polyline(ax, w.points, color="tab:cyan", lw=1.0, ls="--", zorder=1)
    for side, f in pf.flippers.items():
        a = math.radians(f.up_deg if side == raised else f.rest_deg)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        outline = np.asarray(bat_polygon(f), float) @ rot.T + np.asarray(f.pivot)
        ax.add_patch(Polygon(outline, closed=True, fc="tab:orange", ec="0.3", lw=0.6, zorder=2))
    for name, t in sorted(pf.targets.items()):
        n = math.radians(t.facing_deg)
        along = np.array([-math.sin(n), math.cos(n)]) * t.width / 2
        c = np.asarray(t.center)
        _polyline(ax, [c - along, c + along], color="tab:green", lw=4, zorder=3)
        off = np.array([math.cos(n), math.sin(n)]) * -0.022
        ax.text(*(c + off), name, ha="center", va="center", fontsize=8, color="darkgreen",
                fontweight="bold", zorder=4)  # fmt: skip


def shots_figure(pf: Playfield, chosen: pd.DataFrame, tracks: pd.DataFrame, flipper: str = "left",
                 ylim: tuple[float, float] | None = None):  # fmt: skip
    """A panel per shot of :func:`pick_shots`: the playfield, the shot's track (approach
    grey, after the launch dotted), its launch frames (red) and its Deming line
    x = beta1 y + beta0 carried on to the targets."""
    n = len(chosen)
    tb = pf.table
    ys = [t.center[1] for t in pf.targets.values()]
    lo, hi = ylim or (tb.y_min + 0.08, min(tb.y_max, max(ys, default=tb.y_max) + 0.12))
    xlim = (tb.x_min - 0.01, tb.x_max + 0.01)
    aspect = (hi - lo) / (xlim[1] - xlim[0])
    panel_w = WIDTH_IN / max(n, 1)
    fig, axes = plt.subplots(1, max(n, 1), figsize=(WIDTH_IN, panel_w * aspect + 0.9),
                             squeeze=False, sharey=True, layout="constrained")  # fmt: skip
    for ax, (_, shot) in zip(axes[0], chosen.iterrows(), strict=False):
        draw_playfield(ax, pf, raised=flipper)
        tr = tracks[tracks["shot_id"] == shot["shot_id"]].sort_values("t")
        for phase, style in (("approach", dict(color="0.45", lw=1.0)),
                             ("after", dict(color="tab:blue", lw=0.9, ls=":"))):  # fmt: skip
            p = tr[tr["phase"] == phase]
            ax.plot(p["x"], p["y"], zorder=5, label=f"{phase} track", **style)
        launch = tr[tr["phase"] == "launch"]
        b1, b0 = float(shot["beta1"]), float(shot["beta0"])
        y0 = float(launch["y"].min()) if len(launch) else 0.0
        yy = np.array([y0 - 0.02, hi])
        ax.plot(b1 * yy + b0, yy, color="tab:red", lw=1.1, zorder=6, label="Deming line")
        ax.scatter(launch["x"], launch["y"], s=14, color="tab:red", ec="k", lw=0.4, zorder=7,
                   label="launch frames")  # fmt: skip
        ax.plot([shot["x_F"]], [shot["y_F"]], "o", ms=6, mfc="none", mec="k", zorder=7,
                label="z_F (ball at the flip)")  # fmt: skip
        ax.set_title(f"{shot['start']} (shot {int(shot['shot_id'])}): {len(launch)} launch "
                     f"frames\nx = {b1:.3f} y {'+' if b0 >= 0 else '-'} {abs(b0):.4f} m",
                     fontsize=8.5)  # fmt: skip
        ax.set(xlim=xlim, ylim=(lo, hi), aspect="equal")
        ax.set_xlabel("x (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("y (m)", fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    return fig


# Tuning history -----------------------------------------------------------------------------


def tuning_figure(studies: dict, order=("polynomial", "svr", "mlp")):
    """Per predictor: every trial's validation error (log axis) in the order the sampler
    proposed them, the best so far, and the best trial."""
    names = [n for n in order if n in studies] + sorted(set(studies) - set(order))
    fig, axes = plt.subplots(1, len(names), figsize=(WIDTH_IN, 3.3), squeeze=False,
                             layout="constrained")  # fmt: skip
    for ax, name in zip(axes[0], names, strict=True):
        hist = np.array([np.nan if v is None else float(v) for v in studies[name]["history"]])
        trial = np.arange(len(hist))
        ok = np.isfinite(hist)
        best = np.fmin.accumulate(np.where(ok, hist, np.inf))
        top = clip_top(hist[ok])
        inside = ok & (hist <= top)
        ax.scatter(trial[inside], hist[inside], s=14, color="tab:blue", alpha=0.7, label="trial")
        over = ok & (hist > top)
        if over.any():
            ax.scatter(trial[over], np.full(over.sum(), top), marker="^", s=22, color="tab:gray",
                       label="beyond the axis", clip_on=False, zorder=3)  # fmt: skip
        ax.step(trial, np.where(np.isfinite(best), best, np.nan), where="post", color="tab:red",
                label="best so far")  # fmt: skip
        if ok.any():
            k = int(np.nanargmin(np.where(ok, hist, np.nan)))
            ax.plot(k, hist[k], "*", color="tab:red", ms=11, mec="k", mew=0.5, label="best")
        if ok.any():
            low = float(np.min(hist[ok]))
            if top / max(low, 1e-300) > 30:
                ax.set_yscale("log")
            pad = 0.05 * (top - low) if ax.get_yscale() == "linear" else 0.0
            ax.set_ylim(low - pad if pad else low / 1.3, top + pad if pad else top * 1.05)
        distinct = len(np.unique(hist[ok]))
        ax.set_title(f"{name}: {len(hist)} trials ({distinct} distinct values)", fontsize=9)
        ax.set_xlabel("trial")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("validation error (MSE / variance)")
    handles = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    axes[0][0].legend(handles.values(), handles.keys(), fontsize=7)
    return fig


def clip_top(values: np.ndarray, factor: float = 10.0) -> float:
    """The tuning plot's upper limit: all of ``values``, or ``factor`` x their median where
    a few far worse trials (a diverged SVR, 1e5) would squash the rest against the axis."""
    if not len(values):
        return 1.0
    return float(min(np.max(values), factor * np.median(values)))
