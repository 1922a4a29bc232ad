"""Tracking evaluation (issue 3 item 7): our tracker against the synthetic camera's truth.

A scripted player plays the table (the ball kept in play: a drained or lodged ball is
dropped onto the left flipper's ramp again); the synthetic camera renders each frame once;
every method (our GMM tracker, the same tracker on the averaging background, and on
OpenCV's MOG2) tracks that same frame, and a Kalman filter per method filters its
positions. One row per frame and method goes to a table (:data:`FRAMES_SCHEMA`);
:func:`summarise` turns it into the figures the issue sets goals for.

Definitions (per method):

- detection rate: of the frames where the ball is visible, those with a detection within
  ``detect_px`` (3 px) of the true centre;
- centroid RMS: over the detections on the ball (within one ball radius of the truth; a
  detection further off is a false one), px and inches at ``in_per_px`` (0.019, the thesis');
- false detections: detections with no ball visible or more than a ball radius off, as a
  percentage of all frames;
- flipper-state accuracy: detected up/down equal to the truth, over frames and both flippers;
- Kalman velocity RMS: filtered velocity against the true one (m/s), over visible frames
  where the filter holds a track.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa

from pipeline.camera.frame import Frame
from pipeline.estimation.kalman import BallKalman, KalmanParams
from pipeline.sim import events as ev
from pipeline.sim.game import SIDES, PinballGame
from pipeline.sim.scripted import ScriptedPlayer
from pipeline.vision.tracker import BallTracker

IN_PER_PX = 0.019  # the thesis' playfield inches per pixel
GOALS = {
    "detection_rate": 0.995,  # at least
    "centroid_rms_px": 1.0,  # at most
    "false_detection_pct": 0.1,  # at most
    "flipper_accuracy": 0.999,  # at least
}
_AT_MOST = {"centroid_rms_px", "false_detection_pct"}

#: The one declaration of the per-frame table: a row per frame and method.
FRAMES_SCHEMA = pa.schema(
    [
        pa.field("frame", pa.int32(), nullable=False),
        pa.field("t_ns", pa.int64(), nullable=False),
        pa.field("method", pa.string(), nullable=False),
        pa.field("truth_visible", pa.bool_(), nullable=False),
        pa.field("truth_u", pa.float64()),  # NaN when the ball is not in the image
        pa.field("truth_v", pa.float64()),
        pa.field("truth_vx", pa.float64()),  # m/s, playfield frame
        pa.field("truth_vy", pa.float64()),
        pa.field("found", pa.bool_(), nullable=False),
        pa.field("det_u", pa.float64()),  # NaN when not found
        pa.field("det_v", pa.float64()),
        pa.field("det_x", pa.float64()),  # m, playfield frame
        pa.field("det_y", pa.float64()),
        pa.field("error_px", pa.float64()),  # |det - truth|, NaN unless both exist
        pa.field("kf_vx", pa.float64()),  # Kalman velocity, m/s; NaN without a track
        pa.field("kf_vy", pa.float64()),
        pa.field("truth_left_up", pa.bool_(), nullable=False),
        pa.field("truth_right_up", pa.bool_(), nullable=False),
        pa.field("det_left_up", pa.bool_(), nullable=False),
        pa.field("det_right_up", pa.bool_(), nullable=False),
        pa.field("reason", pa.string(), nullable=False),
    ]
)


def make_camera(playfield: str, overrides: dict, seed: int):
    """The synthetic overhead camera of ``playfield`` with ``overrides`` of its parameters
    (``SyntheticCameraParams`` fields; an unknown or bad one is a ValueError naming it)."""
    from pydantic import ValidationError

    from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams

    try:
        params = SyntheticCameraParams.model_validate(overrides or {})
    except ValidationError as e:
        raise ValueError(f"camera parameters: {e}") from None
    return SyntheticCamera(playfield, params, seed=seed)


def tracker_for(camera, model, params=None, debug_dir=None, rim_bias=None) -> BallTracker:
    """A :class:`BallTracker` for ``camera`` (a ``SyntheticCamera`` or anything with ``pf``
    and a posed ``model``) on the background ``model`` as it is, mapping to the playfield
    frame; ``rim_bias`` (a :class:`~pipeline.vision.rim_bias.RimBias`) corrects its centres."""
    from pipeline.camera.mapping import PlayfieldMapping
    from pipeline.vision.build import tracker_on

    mapping = PlayfieldMapping.from_pose(camera.model)
    shape = (camera.model.image_height, camera.model.image_width)
    return tracker_on(camera.pf, mapping, shape, model, params, rim_bias, debug_dir)


# A ball that has moved less than this in this long has lodged: serve a new one.
_STUCK_S, _STUCK_M = 2.0, 0.005


def play_frames(
    camera, playfield: str, seed: int, n_frames: int, fps: float, drop: str = "left.upper"
) -> Iterator[Frame]:
    """``n_frames`` camera frames of scripted play at ``fps`` with a ball always in play.

    The scripted player flips at the ball; when it drains (or lodges) a new ball is dropped
    onto the ``drop`` ramp point, the thesis' collection scenario, so the sequence is play,
    not a ball waiting on the plunger.
    """
    game = PinballGame(playfield, seed=seed)
    player = ScriptedPlayer(np.random.default_rng([seed, 1]))
    game.drop(drop)
    still, last = 0.0, (math.nan, math.nan)
    period = 1.0 / fps
    for _ in range(n_frames):
        player(game)
        events = game.advance(period)
        frame = camera.capture(game)
        yield frame
        x, y, _, _ = game.ball_state()
        if math.hypot(x - last[0], y - last[1]) < _STUCK_M:
            still += period
        else:
            still, last = 0.0, (x, y)
        # A ball off the table for a ramp's transit comes back by itself; a drained one not.
        if any(e.kind == ev.DRAIN for e in events) or still >= _STUCK_S:
            game.drop(drop)
            still, last = 0.0, (math.nan, math.nan)


@dataclass
class MethodRun:
    """One method under evaluation: its tracker and its Kalman filter."""

    name: str
    tracker: BallTracker
    kalman: BallKalman

    @classmethod
    def of(cls, name: str, tracker: BallTracker, kalman: KalmanParams | None = None):
        return cls(name, tracker, BallKalman(kalman))

    def step(self, index: int, frame: Frame) -> dict:
        """Track ``frame`` and return its row of :data:`FRAMES_SCHEMA`."""
        det = self.tracker.track(frame)
        state = self.kalman.update(frame.t_ns, det.xy if det.found else None)
        truth = frame.truth
        nan = math.nan
        t_uv = truth.ball_uv if truth is not None and truth.ball_uv is not None else (nan, nan)
        t_v = (
            truth.ball_velocity
            if truth is not None and truth.ball_velocity is not None
            else (nan, nan)
        )
        visible = bool(truth is not None and truth.ball_visible and truth.ball_uv is not None)
        d_uv = det.uv if det.found else (nan, nan)
        d_xy = det.xy if det.found and det.xy is not None else (nan, nan)
        t_up = truth.flippers_up if truth is not None else {}
        return {
            "frame": index,
            "t_ns": int(frame.t_ns),
            "method": self.name,
            "truth_visible": visible,
            "truth_u": float(t_uv[0]),
            "truth_v": float(t_uv[1]),
            "truth_vx": float(t_v[0]),
            "truth_vy": float(t_v[1]),
            "found": bool(det.found),
            "det_u": float(d_uv[0]),
            "det_v": float(d_uv[1]),
            "det_x": float(d_xy[0]),
            "det_y": float(d_xy[1]),
            "error_px": math.dist(d_uv, t_uv) if det.found and visible else nan,
            "kf_vx": float(state[1]) if state is not None else nan,
            "kf_vy": float(state[4]) if state is not None else nan,
            **{f"truth_{s}_up": bool(t_up.get(s, False)) for s in SIDES},
            **{f"det_{s}_up": bool(det.flippers_up.get(s, False)) for s in SIDES},
            "reason": det.reason,
        }


def evaluate(
    frames: Iterator[Frame],
    methods: list[MethodRun],
    n_frames: int | None = None,
    progress: bool = True,
    skip: dict[str, int] | None = None,
    on_frame: Callable[[int, Frame], None] | None = None,
) -> pd.DataFrame:
    """Feed every frame to every method (``skip[name]`` = n: that method sees every n-th
    frame only); one row per frame and method, in :data:`FRAMES_SCHEMA`'s columns."""
    from tqdm import tqdm

    skip = skip or {}
    rows = []
    bar = tqdm(frames, total=n_frames, desc="tracking", unit="frame", disable=not progress)
    for i, frame in enumerate(bar):
        for m in methods:
            if i % skip.get(m.name, 1) == 0:
                rows.append(m.step(i, frame))
        if on_frame is not None:
            on_frame(i, frame)
    return frames_table(rows)


def frames_table(rows: list[dict]) -> pd.DataFrame:
    """``rows`` as a DataFrame with exactly :data:`FRAMES_SCHEMA`'s columns and types."""
    table = pa.Table.from_pylist(rows, schema=FRAMES_SCHEMA)
    return table.to_pandas()


def summarise(
    frames: pd.DataFrame, radius_px: float, detect_px: float = 3.0, in_per_px: float = IN_PER_PX
) -> dict:
    """The issue's figures per method, each goal beside it with whether it is met."""
    out = {}
    for name, df in frames.groupby("method", sort=False):
        visible = df["truth_visible"].to_numpy()
        found = df["found"].to_numpy()
        err = df["error_px"].to_numpy()
        on_ball = found & visible & (err <= radius_px)
        within = found & visible & (err <= detect_px)
        false = found & ~on_ball
        n_vis = int(visible.sum())
        flip_ok = [(df[f"det_{s}_up"] == df[f"truth_{s}_up"]).to_numpy() for s in SIDES]
        kf = np.hypot(df["kf_vx"] - df["truth_vx"], df["kf_vy"] - df["truth_vy"]).to_numpy()
        kf = kf[visible & np.isfinite(kf)]
        rms = float(np.sqrt(np.mean(err[on_ball] ** 2))) if on_ball.any() else math.nan
        m = {
            "frames": int(len(df)),
            "visible_frames": n_vis,
            "detection_rate": float(within.sum() / n_vis) if n_vis else math.nan,
            "centroid_rms_px": rms,
            "centroid_rms_in": rms * in_per_px,
            "centroid_p99_px": float(np.percentile(err[on_ball], 99)) if on_ball.any() else None,
            "false_detection_pct": float(100.0 * false.sum() / len(df)),
            "false_detections": int(false.sum()),
            "missed_visible": int((visible & ~found).sum()),
            "flipper_accuracy": float(np.mean(np.concatenate(flip_ok))),
            "flipper_errors": int(sum(int((~f).sum()) for f in flip_ok)),
            "kalman_velocity_rms_mps": float(np.sqrt(np.mean(kf**2))) if kf.size else math.nan,
            "kalman_frames": int(kf.size),
        }
        m["goals"] = {
            k: {"goal": g, "value": m[k], "met": _met(k, m[k], g)} for k, g in GOALS.items()
        }
        out[str(name)] = {k: _json(v) for k, v in m.items()}
    return out


def _met(key: str, value: float, goal: float) -> bool:
    if value is None or not math.isfinite(value):
        return False
    return bool(value <= goal) if key in _AT_MOST else bool(value >= goal)


def _json(v):
    """NaN is not JSON: None instead."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
