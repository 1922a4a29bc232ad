"""The thesis' overhead camera as a camera model: wide-angle intrinsics and a pose above the table.

Thesis section 4.1: a 2048x1140 image (an aspect "close to that of the playfield") through an
8.5 mm wide-angle lens with barrel distortion, one pixel ~0.019 in of playfield. The long image
axis therefore runs along the playfield's length: image u grows up the table (+y), image v
grows to the right of the table (+x), so the flippers sit at the left edge of the image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.model import CameraModel
from pipeline.playfield import Playfield

INCH = 0.0254


class OverheadCameraParams(BaseModel):
    """Where the overhead camera hangs and what lens it has (params.yaml ``camera.overhead``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: int = Field(2048, ge=64)
    height: int = Field(1140, ge=64)
    in_per_px: float = Field(0.019, gt=0)  # playfield inches per pixel at the image centre
    distance_m: float = Field(0.9, gt=0.1)  # optical centre to the playfield along the axis
    # Brown-Conrady k1, k2, p1, p2, k3: barrel distortion of a short wide-angle lens.
    distortion: tuple[float, float, float, float, float] = (-0.22, 0.06, 0.0, 0.0, -0.008)
    # Playfield point on the optical axis; None: the middle of the lower playfield (flippers
    # to the targets and bumpers) from :func:`lower_playfield_box`.
    look_at: tuple[float, float] | None = None
    # Mounting errors: roll about the optical axis and tilt of the axis off the plane normal.
    roll_deg: float = 0.0
    tilt_deg: tuple[float, float] = (0.0, 0.0)  # about the image u and v axes
    principal_offset_px: tuple[float, float] = (0.0, 0.0)  # (cx, cy) off the image centre


def lower_playfield_box(pf: Playfield, margin: float = 0.03) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) metres around what the tracker must see: flippers, control region,
    ramp drop points, targets and bumpers, widened by ``margin``."""
    pts = [f.pivot for f in pf.flippers.values()]
    for f in pf.flippers.values():
        for deg in (f.rest_deg, f.up_deg):
            a = math.radians(deg)
            pts.append((f.pivot[0] + f.length * math.cos(a), f.pivot[1] + f.length * math.sin(a)))
    pts += [p for poly in pf.control_region.values() for p in poly]
    pts += [p for r in pf.ramps.values() for p in r.drop_points.values()]
    pts += [t.center for t in pf.targets.values()]
    pts += [b.center for b in pf.bumpers]
    xs, ys = zip(*pts, strict=True)
    tb = pf.table
    return (
        max(min(xs) - margin, tb.x_min),
        min(max(xs) + margin, tb.x_max),
        max(min(ys) - margin, tb.y_min),
        min(max(ys) + margin, tb.y_max),
    )


def base_rotation() -> np.ndarray:
    """Playfield -> camera rotation of a camera looking straight down with u along +y.

    Camera axes in playfield terms: x_cam = +y (u up the table), y_cam = +x (v across it),
    z_cam = -z (looking down onto the plane); a proper rotation (det +1), no mirror.
    """
    return np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def overhead_camera(
    pf: Playfield,
    width: int | None = None,
    height: int | None = None,
    params: OverheadCameraParams | None = None,
    **overrides,
) -> CameraModel:
    """The overhead camera's model, posed above ``pf`` (rvec, tvec map playfield -> camera).

    ``width``/``height`` and ``overrides`` replace fields of ``params``, e.g.
    ``overhead_camera(pf, 640, 356, tilt_deg=(1, 0))``; a smaller image keeps the field of
    view (the focal length scales with the width).
    """
    p = params or OverheadCameraParams()
    if width is not None:
        overrides["width"] = width
    if height is not None:
        overrides["height"] = height
    if overrides:
        p = OverheadCameraParams.model_validate({**p.model_dump(), **overrides})
    # Focal length: distance / (metres per pixel) at 2048 px wide; smaller images scale down.
    m_per_px = p.in_per_px * INCH * (2048 / p.width)
    f = p.distance_m / m_per_px
    k = np.array(
        [
            [f, 0.0, p.width / 2 + p.principal_offset_px[0]],
            [0.0, f, p.height / 2 + p.principal_offset_px[1]],
            [0.0, 0.0, 1.0],
        ]
    )
    if p.look_at is None:
        x0, x1, y0, y1 = lower_playfield_box(pf)
        target = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    else:
        target = np.array([*p.look_at, 0.0])
    extra, _ = cv2.Rodrigues(
        np.radians([p.tilt_deg[0], p.tilt_deg[1], p.roll_deg]).astype(np.float64)
    )
    r = extra @ base_rotation()
    # The optical axis (camera +z, in playfield terms r[2]) passes through the target point.
    centre = target - p.distance_m * r[2]
    tvec = -r @ centre
    rvec, _ = cv2.Rodrigues(r)
    return CameraModel(
        image_width=p.width,
        image_height=p.height,
        camera_matrix=k,
        distortion_coefficients=np.array(p.distortion, dtype=np.float64),
        rms=0.0,
        rvec=rvec.ravel(),
        tvec=tvec,
    )
