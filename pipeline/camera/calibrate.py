"""Zhang calibration from ChArUco views (thesis section 4.1), with a distortion-aware 2nd pass."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera.charuco import BoardSpec, detect
from pipeline.camera.model import CameraModel

# A view needs >= 6 corners to constrain its own 6-dof pose plus something of the intrinsics;
# Zhang's method needs >= 3 such views for focal lengths, centre and distortion.
MIN_CORNERS = 6
MIN_VIEWS = 3


class CalibrationError(RuntimeError):
    """Calibration cannot run; the message lists every view and its corner count."""


@dataclass
class CalibrationReport:
    """What happened to each view: names, corners per pass, which views were used."""

    names: list[str]
    first_pass_corners: list[int]
    corners: list[int]
    used: list[bool]
    first_pass_rms: float
    second_pass: bool


def calibrate(
    images: list[np.ndarray] | list[tuple[str, np.ndarray]],
    spec: BoardSpec,
    second_pass: bool = True,
) -> tuple[CameraModel, dict[str, float], CalibrationReport]:
    """Calibrate from grey or colour views of the board.

    ``images`` are arrays or (name, array) pairs; the names appear in errors and the report.
    Returns the model, the RMS reprojection error (px) of every used view by name, and a report.
    """
    named = [
        item if isinstance(item, tuple) else (f"view {i}", item) for i, item in enumerate(images)
    ]
    names = [name for name, _ in named]
    grays = [_gray(name, img) for name, img in named]
    sizes = {g.shape[::-1] for g in grays}
    if len(sizes) > 1:
        raise CalibrationError(f"views differ in size: {sorted(sizes)}")
    if not grays:
        raise CalibrationError("no views given")
    size = grays[0].shape[::-1]
    board = spec.build()

    detections = [detect(g, board) for g in grays]
    first_counts = [len(ids) for _, ids in detections]
    model, errors, used = _solve(board, detections, names, size)
    first_rms = model.rms
    if second_pass:
        # Under strong distortion a homography from the markers misplaces the corner search
        # windows near the edges; detecting again through the first model recovers them.
        again = [detect(g, board, camera=model) for g in grays]
        # Keep the second pass only where it did not lose corners.
        detections = [
            b if len(b[1]) >= len(a[1]) else a for a, b in zip(detections, again, strict=True)
        ]
        model, errors, used = _solve(board, detections, names, size)
    report = CalibrationReport(
        names=names,
        first_pass_corners=first_counts,
        corners=[len(ids) for _, ids in detections],
        used=used,
        first_pass_rms=first_rms,
        second_pass=second_pass,
    )
    return model, errors, report


def load_images(folder: str | Path) -> list[tuple[str, np.ndarray]]:
    """Every image in ``folder`` (jpg, jpeg, png, bmp, tif, tiff), grey, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: not a folder")
    suffixes = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes)
    if not files:
        raise CalibrationError(f"{folder}: no images (looked for {', '.join(sorted(suffixes))})")
    views = []
    for path in files:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise CalibrationError(f"{path}: cannot be read as an image")
        views.append((path.name, img))
    return views


def _gray(name: str, img: np.ndarray) -> np.ndarray:
    if img is None or img.size == 0:
        raise CalibrationError(f"{name}: empty image")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        raise CalibrationError(f"{name}: need 8-bit images, got {img.dtype}")
    return img


def _solve(board, detections, names, size):
    obj_points, img_points, used_names, used = [], [], [], []
    for name, (corners, ids) in zip(names, detections, strict=True):
        ok = len(ids) >= MIN_CORNERS
        if ok:
            obj, img = board.matchImagePoints(corners.reshape(-1, 1, 2), ids.reshape(-1, 1))
            obj_points.append(obj.reshape(-1, 1, 3).astype(np.float32))
            img_points.append(img.reshape(-1, 1, 2).astype(np.float32))
            used_names.append(name)
        used.append(ok)
    if len(obj_points) < MIN_VIEWS:
        lines = "\n".join(
            f"  {name}: {len(ids)} corners"
            for name, (_, ids) in zip(names, detections, strict=True)
        )
        raise CalibrationError(
            f"too few usable views: {len(obj_points)} of {len(names)} have >= {MIN_CORNERS} "
            f"ChArUco corners, need {MIN_VIEWS}.\n{lines}\n"
            "0 corners where the board is in view: check the squares (x by y) and, for a board\n"
            "with an even row count printed before OpenCV 4.6, the legacy layout."
        )
    result = cv2.calibrateCameraExtended(obj_points, img_points, size, None, None)
    rms, matrix, dist, _rvecs, _tvecs = result[:5]
    per_view = result[-1].ravel()
    model = CameraModel(size[0], size[1], matrix, dist.ravel()[:5], rms)
    return model, dict(zip(used_names, map(float, per_view), strict=True)), used
