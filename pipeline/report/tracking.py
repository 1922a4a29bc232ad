"""Report section of the tracking evaluation (issue 3 item 7, thesis section 4.2.2)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from pipeline.report.html import Section
from pipeline.vision.rim_bias import radial_error

_ROWS = [
    # (summary key, label, goal text, format)
    ("detection_rate", "Detection rate (within 3 px)", ">= 99.5%", "{:.2%}"),
    ("centroid_rms_px", "Centroid RMS error, px", "<= 1.0 px", "{:.3f}"),
    ("centroid_rms_in", "Centroid RMS error, in", "", "{:.4f}"),
    ("false_detection_pct", "False detections, % of frames", "<= 0.1%", "{:.3f}%"),
    ("flipper_accuracy", "Flipper-state accuracy", ">= 99.9%", "{:.3%}"),
    ("kalman_velocity_rms_mps", "Kalman velocity RMS error, m/s", "", "{:.3f}"),
    ("visible_frames", "Frames with the ball visible", "", "{}"),
]


def _cell(summary: dict, key: str, fmt: str) -> str:
    v = summary.get(key)
    if v is None:
        return "n/a"
    text = fmt.format(v)
    goal = summary.get("goals", {}).get(key)
    if goal is not None:
        text += " (met)" if goal["met"] else " (missed)"
    return text


def tracking_section(summary: dict, frames: pd.DataFrame) -> Section:
    """The tracking evaluation: every method's figures beside the goals, the centroid error
    histogram of each method, and what the figures mean.

    ``summary`` is ``reports/details/tracking.json`` (method -> figures, see
    :func:`pipeline.vision.evaluate.summarise`), ``frames`` the per-frame table.
    """
    methods = [m for m in summary if isinstance(summary[m], dict) and "goals" in summary[m]]
    sec = Section("Ball and flipper tracking")
    sec.text(
        "The synthetic overhead camera renders scripted play (blinking lamps, camera shake, "
        "a chrome ball and its shadow, motion blur, sensor noise) with exact truth; each frame "
        "is tracked by the pipeline of thesis Figure 4.9 on our per-pixel GMM background "
        "(eq 4.3), on the averaging background (eq 4.2) and on OpenCV's MOG2, and each "
        "method's positions are filtered by the Kalman filter of section 4.2.3."
    )
    header = ["Figure", "Goal", *methods]
    rows = [
        [label, goal, *(_cell(summary[m], key, fmt) for m in methods)]
        for key, label, goal, fmt in _ROWS
    ]
    sec.table(header, rows, caption="Tracking on the synthetic sequence, per method")
    sec.text(
        "Detection rate: ball-visible frames with a detection within 3 px of the true centre. "
        "Centroid RMS: over detections on the ball (within one ball radius), inches at the "
        "thesis' 0.019 in/px. False detections: detections with no ball visible or more than "
        "a ball radius off.",
        note=True,
    )
    rim = summary.get("rim_bias") or {}
    if rim.get("coef_px"):
        c1, c2 = rim["coef_px"]
        sec.text(
            "Our tracker's centres are corrected for the chrome rim's offset: the rim facing "
            "the camera's nadir mirrors the floor beside the ball and reads as table, so the "
            "blob's centre lies outward of the ball's. Fitted on "
            f"{rim['used']} balls at random places before the sequence: "
            f"b(t) = {c1:.3f} t {c2:+.3f} t^2 px outward, t the distance from the nadir over "
            f"the focal length; centre RMS on those balls {rim['rms_px']['before']:.3f} px "
            f"before, {rim['rms_px']['after']:.3f} px after."
        )
        if not frames.empty and methods:
            sec.figure(_radial_figure(frames, methods, rim["nadir_uv"]), (
                "Radial centre error (outward of the nadir: > 0) against the distance from "
                "the nadir, per method, mean per 100 px (ours corrected)"
            ))  # fmt: skip
    if not frames.empty and methods:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        err = frames["error_px"].to_numpy()
        top = float(np.nanpercentile(err, 99.5)) if np.isfinite(err).any() else 3.0
        bins = np.linspace(0.0, max(3.0, min(top, 10.0)), 50)
        clipped = []
        for m in methods:
            e = frames.loc[frames["method"] == m, "error_px"].dropna().to_numpy()
            if e.size:
                # Errors past the last bin are counted in it: the tail stays visible.
                over = int((e >= bins[-1]).sum())
                clipped.append(f"{m} {over} of {e.size} ({over / e.size:.0%})")
                e = np.clip(e, 0.0, bins[-1])
                ax.hist(e, bins=bins, histtype="step", linewidth=1.5, label=m, density=True)
        ax.axvline(3.0, color="k", linestyle="--", linewidth=1, label="3 px")
        ax.set_xlabel(f"centroid error, px (>= {bins[-1]:g} px counted in the last bin)")
        ax.set_ylabel("density (1/px)")
        ax.legend()
        sec.figure(fig, (
            "Centroid error against the truth, per method (detections only). The axis stops "
            f"at {bins[-1]:g} px: errors of {bins[-1]:g} px or more are counted in its last "
            f"bin, so a bar there is the tail, not a peak ({', '.join(clipped)})."
        ))  # fmt: skip
    if "randomised" in summary:
        _randomised(sec, summary["randomised"])
    return sec


def _randomised(sec: Section, r: dict) -> None:
    """The tracker on randomised realistic cameras (pipeline/vision/randomised_eval.py),
    per session, and crops of what such cameras film."""
    from pipeline.camera.realism_samples import training_clips

    q = r["pooled"]
    sec.text(
        f"The same tracker on {len(r['sessions'])} sessions of {r['settings']['seconds']:g} s "
        "of play, each through a camera drawn from the realistic preset's ranges "
        "(pipeline/camera/realism.py: the chrome ball as a mirror, exposure blur, shot and "
        "read noise, a rolling shutter with mains flicker, JPEG, white balance, inserts and "
        "flashers, hands, a busier print), each with its own background fitted on "
        f"{r['settings']['empty']} empty frames: pooled recall {q['recall']:.2%}, precision "
        f"{q['precision']:.2%}, median centre error {q['median_error_px']:.2f} px (goals: "
        ">= 99%, >= 99%, <= 1 px). These are frames of our own renderer made to look like a "
        "phone's: a check that the tracker copes with those effects, not a figure on real "
        "footage (score that with `rig track-eval`)."
    )
    rows = [
        [s["session"], "x".join(str(v) for v in s["camera"].get("size", ())),
         f"{s['recall']:.2%}", f"{s['precision']:.2%}",
         f"{s['median_error_px']:.2f}", f"1/{1 / s['camera']['exposure_s']:.0f}",
         s["camera"]["jpeg_quality"], f"{s['camera']['flicker_depth']:.2f}",
         f"{s['camera']['row_time_s'] * 1e6:.1f}"]
        for s in r["sessions"]
    ]  # fmt: skip
    sec.table(
        ["session", "size", "recall", "precision", "median error (px)", "exposure (s)", "JPEG q",
         "flicker depth", "row time (us)"],
        rows,
        caption="The tracker per randomised realistic camera",
    )  # fmt: skip
    tiles = []
    for frames, centres in training_clips(0, (854, 480), clips=8, length=1):
        u, v = centres[-1]
        if not np.isfinite(u):
            continue
        padded = np.pad(frames[-1], ((40, 40), (40, 40), (0, 0)))
        tiles.append(padded[int(v) : int(v) + 80, int(u) : int(u) + 80, ::-1])
    if tiles:
        fig, axes = plt.subplots(2, 4, figsize=(7, 3.6))
        for ax, tile in zip(axes.flat, tiles + [None] * 8, strict=False):
            ax.axis("off")
            if tile is not None:
                ax.imshow(tile, interpolation="nearest")
        sec.figure(
            fig,
            "Crops (80 px) around the ball in frames of randomised realistic cameras at "
            "854 x 480 (pipeline/camera/realism_samples.py): what the tracker above and the "
            "learned detector's training see.",
            photo=True,
        )


def _radial_figure(frames: pd.DataFrame, methods: list[str], nadir_uv) -> plt.Figure:
    """Mean radial error of each method's detections on the ball per 100 px from the nadir."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for m in methods:
        f = frames[(frames["method"] == m) & frames["found"] & (frames["error_px"] < 10)]
        if f.empty:
            continue
        radial, rho = radial_error(
            f[["truth_u", "truth_v"]].to_numpy(), f[["det_u", "det_v"]].to_numpy(), nadir_uv
        )
        bins = (rho // 100).astype(int)
        xs = np.unique(bins)
        ax.plot(100 * xs + 50, [radial[bins == b].mean() for b in xs], marker="o", label=m)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("distance from the nadir, px")
    ax.set_ylabel("mean radial error, px")
    ax.legend()
    return fig
