"""The chrome ball's rim bias: the tracker's centre lies outward of the ball's.

A chrome ball mirrors what is around it. Seen from the side (anywhere but straight below
the camera), the rim facing the camera's nadir mirrors the floor beside the ball, which the
background model reads as table or as the ball's shadow: the blob loses a crescent on that
side and its centre, centroid and fitted circle alike, moves away from the nadir. On the
stage's camera that is ~0.3 px at 400 px from the nadir and ~0.8 px at the image's edge,
the same for still and rolling balls, and nothing across the radial line: it is most of
the tracker's centroid error there and all of its bias.

The silhouette itself is not the cause (its centre is within 0.05 px of the image of the
ball's centre), so the offset is measured, not derived: :func:`measure` renders balls at
seeded random places on the table (still and rolling, lamps and GI of random times), tracks
each from scratch and fits the radial offset as ``b(t) = c1 t + c2 t^2`` px, where
``t`` is the distance from the nadir's pixel over the focal length (about the tangent of
the angle the ball is seen at). :class:`RimBias` takes it back off each detection.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pipeline.io import write_json


@dataclass(frozen=True)
class RimBias:
    """The radial offset of detected ball centres, ``coef`` = (c1, c2) px at ``t`` = 1.

    ``nadir_uv`` is the pixel straight below the camera (where the offset is 0), ``focal_px``
    the focal length that ``t`` is measured in."""

    nadir_uv: tuple[float, float]
    focal_px: float
    coef: tuple[float, float]

    def offset(self, uv: tuple[float, float]) -> tuple[float, float]:
        """The (du, dv) px a ball centred at ``uv`` is detected off by (outward: > 0)."""
        du, dv = uv[0] - self.nadir_uv[0], uv[1] - self.nadir_uv[1]
        rho = math.hypot(du, dv)
        if rho == 0.0:
            return 0.0, 0.0
        t = rho / self.focal_px
        b = self.coef[0] * t + self.coef[1] * t * t
        return b * du / rho, b * dv / rho

    def correct(self, uv: tuple[float, float]) -> tuple[float, float]:
        """The ball's centre from the centre detected at ``uv`` (the offset taken back off;
        the offset changes by ~1e-3 px per px, so evaluating it at ``uv`` is exact enough)."""
        du, dv = self.offset(uv)
        return uv[0] - du, uv[1] - dv

    def to_dict(self) -> dict:
        return {
            "nadir_uv": list(self.nadir_uv),
            "focal_px": self.focal_px,
            "coef": list(self.coef),
        }

    @classmethod
    def from_dict(cls, d: dict) -> RimBias:
        try:
            nadir = tuple(float(c) for c in d["nadir_uv"])
            coef = tuple(float(c) for c in d["coef"])
            focal = float(d["focal_px"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(
                f"a rim bias needs nadir_uv [u, v], focal_px and coef [c1, c2]: {e!r}"
            ) from e
        if len(nadir) != 2 or len(coef) != 2 or not focal > 0:
            raise ValueError(
                f"rim bias: nadir_uv {nadir} and coef {coef} need two numbers each, "
                f"focal_px {focal} must be > 0"
            )
        return cls(nadir, focal, coef)  # type: ignore[arg-type]

    def save(self, path: str | Path) -> None:
        write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> RimBias:
        path = Path(path)
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError, ValueError) as e:
            raise ValueError(f"{path}: not a rim bias file ({e}); rerun the tracking stage") from e


def for_mapping(mapping, coef: tuple[float, float]) -> RimBias:
    """A :class:`RimBias` of ``coef`` for the camera of ``mapping`` (a ``PlayfieldMapping``
    onto the plane of the ball's centre): its nadir's pixel and focal length."""
    nadir = mapping.to_pixels(np.array([mapping.nadir()]))[0]
    k = mapping.camera.camera_matrix
    focal = float(math.sqrt(k[0, 0] * k[1, 1]))
    return RimBias((float(nadir[0]), float(nadir[1])), focal, (float(coef[0]), float(coef[1])))


def measure(
    camera,
    model,
    params=None,
    samples: int = 600,
    seed: int = 0,
    max_speed_mps: float = 4.0,
    max_error_px: float = 5.0,
    progress: bool = False,
) -> tuple[RimBias, dict]:
    """The rim bias of our tracker on background ``model`` through ``camera`` (a
    ``SyntheticCamera``: exact truth), from ``samples`` balls at seeded random places on
    the table where the fixed mask lets the whole ball be seen, each at a random speed up to
    ``max_speed_mps`` and a random time, tracked by a fresh tracker (the whole-frame search).
    Detections more than ``max_error_px`` off (another blob) do not count.

    Returns (the fitted bias, figures of the fit: samples used, radial mean and centre RMS
    on these balls before and after the correction)."""
    from pipeline.vision.evaluate import tracker_for

    rng = np.random.default_rng(seed)
    tracker = tracker_for(camera, model, params)
    mapping, mask, r_px = tracker.mapping, tracker.geo.fixed_mask, tracker.radius
    t = camera.pf.table
    h, w = mask.shape
    offsets = np.array([(0, 0), (r_px, 0), (-r_px, 0), (0, r_px), (0, -r_px)])
    truth, found = [], []
    with camera.noise_stream(int(rng.integers(2**63))):
        bar = tqdm(total=samples, desc="rim bias", unit="ball", disable=not progress, leave=False)
        tries = 0
        while len(truth) < samples and tries < 50 * samples:
            tries += 1
            x, y = rng.uniform(t.x_min, t.x_max), rng.uniform(t.y_min, t.y_max)
            speed, heading = rng.uniform(0, max_speed_mps), rng.uniform(0, 2 * math.pi)
            when = rng.uniform(0, 600)  # lamps and GI of a random time
            uv = mapping.to_pixels(np.array([(x, y)]))[0]
            pts = np.rint(uv + offsets).astype(int)
            if not ((pts >= 0).all() and (pts[:, 0] < w).all() and (pts[:, 1] < h).all()):
                continue
            if not (mask[pts[:, 1], pts[:, 0]] == 255).all():
                continue
            ball = (x, y, speed * math.cos(heading), speed * math.sin(heading))
            frame = camera.ball_frame(ball, when)
            tracker.reset()
            det = tracker.track(frame)
            truth.append(frame.truth.ball_uv)
            found.append(det.uv if det.found else (math.nan, math.nan))
            bar.update(1)
        bar.close()
    truth_a, det_a = np.asarray(truth, float), np.asarray(found, float)
    err = det_a - truth_a
    ok = np.hypot(err[:, 0], err[:, 1]) <= max_error_px  # NaN (not found) is not
    if ok.sum() < 20:
        raise ValueError(
            f"only {int(ok.sum())} of {len(truth)} calibration balls were found within "
            f"{max_error_px} px: the tracker or the background model is broken; fix them "
            "before measuring the rim bias"
        )
    zero = for_mapping(mapping, (0.0, 0.0))
    radial, rho = radial_error(truth_a[ok], det_a[ok], zero.nadir_uv)
    tt = rho / zero.focal_px
    coef, *_ = np.linalg.lstsq(np.column_stack([tt, tt * tt]), radial, rcond=None)
    bias = dataclasses.replace(zero, coef=(float(coef[0]), float(coef[1])))
    corrected = np.array([bias.correct(tuple(d)) for d in det_a[ok]])
    fixed = corrected - truth_a[ok]
    after, _ = radial_error(truth_a[ok], corrected, zero.nadir_uv)
    stats = {
        "samples": len(truth),
        "used": int(ok.sum()),
        "coef_px": [float(c) for c in coef],
        "nadir_uv": list(bias.nadir_uv),
        "radial_mean_px": {"before": float(radial.mean()), "after": float(after.mean())},
        "rms_px": {"before": _rms(err[ok]), "after": _rms(fixed)},
        "max_t": float(tt.max()),
    }
    return bias, stats


def radial_error(truth_uv, detected_uv, nadir_uv) -> tuple[np.ndarray, np.ndarray]:
    """The component of each detection's error (``detected_uv`` - ``truth_uv``, (N, 2) px)
    along the line from the nadir out through the truth (outward: > 0), and the truth's
    distance from the nadir (px): (radial (N,), distance (N,))."""
    truth = np.asarray(truth_uv, np.float64).reshape(-1, 2)
    err = np.asarray(detected_uv, np.float64).reshape(-1, 2) - truth
    out = truth - np.asarray(nadir_uv, np.float64)
    rho = np.hypot(out[:, 0], out[:, 1])
    return np.einsum("ij,ij->i", err, out) / np.maximum(rho, 1e-9), rho


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", e, e))))
