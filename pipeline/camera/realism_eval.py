"""The loop's ball tracker on independent frames of the realistic synthetic camera (issue 26).

``python -m pipeline.camera.realism_eval [--params params.yaml] [--out FILE]`` renders, per
image size, the ``camera:`` section of the params file at the realistic preset
(:func:`pipeline.camera.realism.realistic`, at the loop's ``camera_hz``; ``--off`` turns
effects off), fits the GMM background with the background stage's function and settings on
``--empty`` empty frames spread over ``--empty-span-s`` (GI normalised when
``loop.perception.gi_compensation``), and tracks, each from a reset tracker
as ``rig track-eval`` tracks frames that are not consecutive:

- ``--frames`` frames with a ball at a random place of the lower playfield, rolling at up to
  ``--max-speed`` m/s in a random direction, at random times of a minute (GI and lamps);
- as many empty frames as ``--empty`` at other times of the minute (precision: a
  detection there is false).

The tracker is the loop profile's (``loop.perception.tracker``), and the same with
``disc_search`` off; no rim-bias correction (it moves centres by ~0.1 px). A detection
counts when it lies within max(the ball's radius, half the streak's length + radius) of the
true centre, the rule of :mod:`pipeline.vision.track_eval`. Seeds: ``background.seed``
of the params file: the camera and its empty frames, and (with the width) the balls;
``--seed`` draws other balls.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera import realism as rl
from pipeline.camera.realism_samples import _places, ball_radius_px
from pipeline.camera.synthetic import SyntheticCamera, camera_params

SIZES = ((854, 480), (1024, 570))
DEFAULT_OUT = Path("reports/realism_eval.json")  # git-tracked: no stage makes it
# ``--off NAME``: the realistic preset with one effect off (which effect costs the tracker).
OFF: dict[str, dict] = {
    "mirror": {"realism": {"mirror": {"enabled": False}}},
    "sensor": {"realism": {"sensor": {"lens_blur_px": 0.0, "full_well_e": 0.0}}},
    "shutter": {"realism": {"shutter": {"row_time_s": 0.0}}},
    "jpeg": {"realism": {"compression": {"jpeg_quality": 0}}},
    "colour": {"realism": {"colour": {"light_k": 0.0}}},
    "flicker": {"realism": {"flicker": {"depth": 0.0}}},
    "game_lights": {"realism": {"game_lights": {"insert_hold_s": 0.0, "flasher_s": 0.0}}},
    "hands": {"realism": {"hands": {"period_s": 0.0}}},
    "art": {"realism": {"art": {"features_per_m2": 0.0}}},
    "exposure": {"exposure_s": 0.001},
    "shake": {"shake_px": 0.0},
}


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"size {text!r}: write it as WIDTHxHEIGHT, e.g. 854x480"
        ) from None
    return w, h


def _travel_px(cam: SyntheticCamera, ball) -> float:
    """How far (px) the ball's image centre moves during the exposure."""
    x, y, vx, vy = ball
    r, e = cam.pf.ball.radius, 1e-3
    q = cam.model.project(np.array([[x, y, r], [x + vx * e, y + vy * e, r]]))
    return float(np.linalg.norm(q[1] - q[0]) / e * cam.params.exposure_s)


def evaluate_size(params_path: Path, size: tuple[int, int], frames: int, empty: int,
                  max_speed: float, seed: int | None, misses: Path | None = None,
                  off: Sequence[str] = (), span_s: float = 10.0) -> dict:  # fmt: skip
    """Scores of both tracker variants on one image size (see the module doc), with the
    effects named in ``off`` (keys of :data:`OFF`) turned off."""
    from pipeline.params import load_section
    from pipeline.profile import load_profile
    from pipeline.vision.background import BackgroundParams, fit_backgrounds
    from pipeline.vision.build import compensated
    from pipeline.vision.evaluate import tracker_for

    profile = load_profile(params_path)
    bp = load_section(params_path, "background", BackgroundParams).model_copy(
        update={"frames": empty}
    )
    params = rl.realistic(camera_params(params_path, profile.camera_hz, size))
    if off:
        raw = params.model_dump()
        for name in off:
            raw = rl._merge(raw, OFF[name])
        params = type(params).model_validate(raw)
    t0 = time.perf_counter()
    cam = SyntheticCamera(profile.playfield, params, seed=bp.seed)
    # A user picks empty frames from a video of some seconds: spread over the lamps' cycles
    # (consecutive frames of 0.5 s miss most lamp states, and a lit insert is ball-sized).
    stack = np.stack([f.image for f in cam.empty_frames(empty, period_s=span_s / empty)])
    gmm, _ = fit_backgrounds(stack, bp, profile.perception.gi_compensation)
    model = compensated(gmm, profile.perception)
    rng = np.random.default_rng([bp.seed if seed is None else seed, size[0]])
    balls = []
    for x, y in _places(cam, rng, frames):
        speed, a = rng.uniform(0, max_speed), rng.uniform(0, 2 * math.pi)
        balls.append((x, y, speed * math.cos(a), speed * math.sin(a)))
    shown = [cam.ball_frame(b, float(rng.uniform(0, 60))) for b in balls]
    others = cam.empty_frames(empty, seed=int(rng.integers(2**31)), period_s=60 / empty)
    render_s = time.perf_counter() - t0
    out = {"width": size[0], "height": size[1], "exposure_s": params.exposure_s,
           "render_s": render_s}  # fmt: skip
    base = profile.perception.tracker
    for name, tp in (
        ("shipped", base),
        ("no_disc_search", base.model_copy(update={"disc_search": False})),
    ):  # noqa: E501
        tracker = tracker_for(cam, model, tp)
        errors, found, tp_n, reasons = [], 0, 0, {}
        for k, (ball, f) in enumerate(zip(balls, shown, strict=True)):
            tracker.reset()
            det = tracker.track(f.image)
            found += bool(det.found)
            r = ball_radius_px(cam, ball[:2])
            tol = max(r, r + 0.5 * _travel_px(cam, ball))
            hit = det.found and f.truth.ball_uv and math.dist(det.uv, f.truth.ball_uv) <= tol
            if hit:
                tp_n += 1
                errors.append(math.dist(det.uv, f.truth.ball_uv))
            else:
                reasons[det.reason] = reasons.get(det.reason, 0) + 1
                if misses is not None and name == "shipped":
                    _save_miss(misses, f"{size[0]}x{size[1]}_{k:02d}", f, det, r, ball)
        false_empty = 0
        for f in others:
            tracker.reset()
            false_empty += bool(tracker.track(f.image).found)
        detections = found + false_empty
        out[name] = {
            "frames_with_ball": len(shown),
            "empty_frames": len(others),
            "tp": tp_n,
            "fp_on_empty": false_empty,
            "recall": tp_n / len(shown),
            "precision": tp_n / detections if detections else None,
            "median_error_px": float(np.median(errors)) if errors else None,
            "miss_reasons": reasons,
        }
    return out


def _save_miss(folder: Path, stem: str, frame, det, radius: float, ball) -> None:
    """A 4x crop of a missed ball (truth green, the detection red if elsewhere) as PNG."""
    folder.mkdir(parents=True, exist_ok=True)
    u, v = frame.truth.ball_uv
    half = int(4 * radius)
    pad = cv2.copyMakeBorder(frame.image, half, half, half, half, cv2.BORDER_CONSTANT)
    crop = pad[int(v) : int(v) + 2 * half, int(u) : int(u) + 2 * half].copy()
    crop = cv2.resize(crop, None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST)
    cv2.circle(crop, (4 * half, 4 * half), int(4 * radius), (0, 255, 0), 1)
    speed = math.hypot(ball[2], ball[3])
    cv2.imwrite(str(folder / f"{stem}_{det.reason}_{speed:.1f}mps.png"), crop)


def run(params_path: Path, sizes, frames: int, empty: int, max_speed: float, seed: int | None,
        out: Path, misses: Path | None = None, off: Sequence[str] = (),
        span_s: float = 10.0) -> dict:  # fmt: skip
    """Evaluate every size, write the JSON to ``out`` atomically; returns it."""
    from pipeline.io import write_json
    from pipeline.provenance import git_commit

    result = {
        "preset": "realistic",
        "off": list(off),
        # What made it (a git-tracked report: it outlives the machine that ran it).
        "commit": git_commit(Path(__file__).resolve().parents[2]),
        "params": str(params_path),
        "frames": frames,
        "empty": empty,
        "max_speed_mps": max_speed,
        "empty_span_s": span_s,
        "seed": seed,
        "sizes": [
            evaluate_size(params_path, s, frames, empty, max_speed, seed, misses, off, span_s)
            for s in sizes
        ],
    }
    write_json(out, result)
    return result


def table(result: dict) -> str:
    """The scores as a small text table."""
    lines = [f"{'size':>9}  {'tracker':<15} {'recall':>8} {'precision':>9} {'median px':>9}"]
    for s in result["sizes"]:
        for name in ("shipped", "no_disc_search"):
            m = s[name]
            prec = "-" if m["precision"] is None else f"{m['precision']:.2f}"
            err = "-" if m["median_error_px"] is None else f"{m['median_error_px']:.2f}"
            lines.append(
                f"{s['width']}x{s['height']:<4} {name:<15} "
                f"{m['tp']:>3}/{m['frames_with_ball']:<4} {prec:>9} {err:>9}"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (see the module doc)."""
    ap = argparse.ArgumentParser(prog="python -m pipeline.camera.realism_eval",
                                 description=__doc__.splitlines()[0])  # fmt: skip
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--sizes", type=_size, nargs="+", default=list(SIZES))
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--empty", type=int, default=25)
    ap.add_argument("--empty-span-s", type=float, default=10.0,
                    help="the background's empty frames span this many seconds")  # fmt: skip
    ap.add_argument("--max-speed", type=float, default=3.0, help="m/s")
    ap.add_argument("--seed", type=int, default=None, help="default: background.seed")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--off", nargs="*", default=[], choices=sorted(OFF),
                    help="turn these effects of the preset off")  # fmt: skip
    ap.add_argument("--misses", type=Path, default=None, help="save crops of misses here")
    a = ap.parse_args(argv)
    if a.frames < 1 or a.empty < 2 or a.max_speed < 0 or not a.empty_span_s > 0:
        ap.error("--frames >= 1, --empty >= 2, --max-speed >= 0, --empty-span-s > 0, please")
    try:
        result = run(a.params, a.sizes, a.frames, a.empty, a.max_speed, a.seed, a.out, a.misses,
                     a.off, a.empty_span_s)  # fmt: skip
    except (ValueError, FileNotFoundError) as e:
        print(f"realism_eval: {e}", file=sys.stderr)
        return 2
    print(table(result))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
