"""Labels of a collected shot: z_F from the Kalman state, (beta1, beta0) from the launch.

For each shot (thesis 5.1.2), with the loop profile the shots were collected under
(:class:`pipeline.profile.LoopProfile`: the same filter, decision lead and launch judging the
loop and the evaluation use): the approach frames known when the flip was decided go
through the ball's Kalman filter, whose state predicted to the flip instant gives
z_F = (x_F, y_F, xdot_F, ydot_F); the launch phase (:mod:`pipeline.shots.launch`) is fitted
by Deming regression to the line x = beta1 * y + beta0 (eq 5.5). A shot that cannot be
labelled keeps its row with NaN labels and a reason in ``flags``: nothing is dropped, and
:func:`label_shots` counts every reason.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pandas as pd

from pipeline.estimation.kalman import BallKalman, KalmanParams
from pipeline.playfield import Playfield
from pipeline.profile import LoopProfile
from pipeline.shots.deming import launch_line
from pipeline.shots.launch import NO_LAUNCH, TOO_FEW, launch_segment
from pipeline.shots.schema import UNLABELLED

NO_STATE = "no_state_at_flip"  # the filter had no track of the approach at the flip
FLAT_LAUNCH = "launch_parallel_to_x"  # y constant: eq 5.5 has no finite beta1
Z_COLUMNS = ("x_F", "y_F", "xdot_F", "ydot_F")
BETA_COLUMNS = ("beta1", "beta0")


def z_at_flip(t, x, y, flip_time: float, params: KalmanParams) -> tuple[float, ...] | None:
    """z_F: the Kalman filter run over the approach frames, predicted to ``flip_time``.

    ``t`` in s (frames before the flip only), positions in m, NaN where not seen. None when
    the filter holds no track at the flip (no frames, or the ball was lost just before).
    """
    kf = BallKalman(params)
    for ti, xi, yi in zip(t, x, y, strict=True):
        kf.update(_ns(ti), (xi, yi))
    if not kf.tracking or (_ns(flip_time) - kf.t_ns) * 1e-9 > params.max_gap_s:
        return None
    return BallKalman.z(kf.state_at(_ns(flip_time)))


# Slack for the actuator's timing jitter (+-0.5 us) in "frame at or before flip - lead T".
_EDGE_SLACK_S = 1e-5


def decision_frames(t: np.ndarray, flip_time: float, lead_frames: int = 1) -> np.ndarray:
    """Mask of the frames known when the flip was decided: those before ``flip_time`` by
    ``lead_frames`` frame periods or more (0: every frame before the flip). The period is
    the median spacing of the frames before the flip (the camera rate is not in the track)."""
    t = np.asarray(t, float)
    before = t < flip_time
    if lead_frames == 0 or before.sum() < 2:
        return before
    period = float(np.median(np.diff(t[before])))
    return t <= flip_time - lead_frames * period + _EDGE_SLACK_S


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def label_shot(
    shot: dict, track: pd.DataFrame, pf: Playfield, profile: LoopProfile
) -> tuple[dict, np.ndarray]:
    """Labels of one shot row and the phase of each of its ``track`` frames (time order).

    Returns the updated row (z_F, beta1, beta0, launch_points, flags) and the phases with
    "launch" set on the launch frames.
    """
    row = dict(shot)
    phase = track["phase"].to_numpy(dtype=object).copy()
    t, x, y = (track[c].to_numpy(float) for c in ("t", "x", "y"))
    j = profile.judging
    before = decision_frames(t, shot["flip_time"], profile.lead_frames)
    z = z_at_flip(t[before], x[before], y[before], shot["flip_time"], profile.kalman_params())
    for name, v in zip(Z_COLUMNS, z or (math.nan,) * 4, strict=True):
        row[name] = v
    row["beta1"] = row["beta0"] = math.nan
    row["launch_points"] = 0
    flags = []
    if z is None:
        flags.append(NO_STATE)
    seg = launch_segment(
        t, x, y, shot["flip_time"], pf.flippers[j.flipper], pf.ball.radius, j.launch()
    )
    if seg is None:
        flags.append(NO_LAUNCH)
    else:
        start, stop = seg
        phase[start:stop] = "launch"
        row["launch_points"] = stop - start
        if stop - start < j.min_points:
            flags.append(TOO_FEW)
        else:
            b1, b0 = launch_line(x[start:stop], y[start:stop], j.delta)
            if math.isfinite(b1):
                row["beta1"], row["beta0"] = b1, b0
            else:
                flags.append(FLAT_LAUNCH)
    row["flags"] = ",".join(flags)
    return row, phase


def label_shots(
    shots: pd.DataFrame, tracks: pd.DataFrame, pf: Playfield, profile: LoopProfile
) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Label every shot; returns (shots, tracks with launch phases, summary counts).

    A shot that arrives with a collector flag other than "unlabelled" keeps that flag and
    its row (it is not labelled: the collector already knows it is unusable).
    """
    missing = {"shot_id", "flip_time", "flags"} - set(shots.columns)
    missing |= {"shot_id", "t", "x", "y", "phase"} - set(tracks.columns)
    if missing:
        raise ValueError(
            f"shots/tracks lack columns {sorted(missing)}: expected the SHOTS and "
            "TRACKS schemas of pipeline/shots/schema.py"
        )
    tracks = tracks.sort_values(["shot_id", "t"], kind="stable").reset_index(drop=True)
    by_shot = {sid: idx for sid, idx in tracks.groupby("shot_id").indices.items()}
    phases = tracks["phase"].to_numpy(dtype=object).copy()
    rows, reasons = [], Counter()
    for shot in shots.to_dict("records"):
        if shot["flags"] not in ("", UNLABELLED):
            rows.append(shot)
            reasons.update(shot["flags"].split(","))
            continue
        idx = by_shot.get(shot["shot_id"])
        if idx is None:
            shot = {**shot, "launch_points": 0, "flags": "no_track"}
            rows.append(shot)
            reasons["no_track"] += 1
            continue
        row, phase = label_shot(shot, tracks.iloc[idx], pf, profile)
        phases[idx] = phase
        rows.append(row)
        if row["flags"]:
            reasons.update(row["flags"].split(","))
    out = pd.DataFrame(rows, columns=shots.columns)
    tracks = tracks.assign(phase=phases)
    usable = out["flags"] == ""
    pts = out.loc[usable, "launch_points"]
    summary = {
        "shots": int(len(out)),
        "labelled": int(usable.sum()),
        "flagged": int((~usable).sum()),
        "flag_reasons": dict(sorted(reasons.items())),
        "labelled_per_split": {k: int(v) for k, v in out[usable].groupby("split").size().items()}
        if "split" in out
        else {},
        "launch_points_median": float(pts.median()) if len(pts) else None,
        "launch_points_min": int(pts.min()) if len(pts) else None,
    }
    return out, tracks, summary


def labelled(shots: pd.DataFrame, split: str | None = None) -> pd.DataFrame:
    """The usable shots (no flag, finite labels), of one split when given."""
    missing = {"flags", "split", *Z_COLUMNS, *BETA_COLUMNS} - set(shots.columns)
    if missing:
        raise ValueError(f"shot table lacks {sorted(missing)}: give datasets/labels/shots.parquet")
    ok = shots["flags"].eq("") & np.isfinite(shots[[*Z_COLUMNS, *BETA_COLUMNS]]).all(axis=1)
    if split is not None:
        ok &= shots["split"].eq(split)
    return shots[ok]


def arrays(shots: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(Z, Y): z_F as (N, 4) and (beta1, beta0) as (N, 2)."""
    return shots[list(Z_COLUMNS)].to_numpy(float), shots[list(BETA_COLUMNS)].to_numpy(float)
