"""Pinhole + Brown-Conrady camera model, saved as OpenCV-compatible YAML.

The tracker corrects points, never whole frames (thesis section 4.2): ``undistort_points``
maps a detected centroid to ideal coordinates, ``project`` is its inverse.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.io import atomic_write

# OpenCV's default runs 5 iterations and never checks convergence, leaving errors of several
# pixels near the corners of a strongly distorted image (NOTES.md); these bring them to ~0.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


class CameraModelError(ValueError):
    """A camera model file or value that cannot be used; the message names file and key."""


@dataclass
class CameraModel:
    """Intrinsics, distortion (k1, k2, p1, p2, k3) and optional pose of the playfield plane."""

    image_width: int
    image_height: int
    camera_matrix: np.ndarray
    distortion_coefficients: np.ndarray
    rms: float = float("nan")
    rvec: np.ndarray | None = None
    tvec: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.image_width = int(self.image_width)
        self.image_height = int(self.image_height)
        self.camera_matrix = np.asarray(self.camera_matrix, dtype=np.float64).reshape(3, 3)
        dist = np.asarray(self.distortion_coefficients, dtype=np.float64).ravel()
        if dist.size not in (4, 5, 8, 12, 14):
            raise CameraModelError(
                f"distortion_coefficients: need 4, 5, 8, 12 or 14 values, got {dist.size}"
            )
        self.distortion_coefficients = dist
        self.rms = float(self.rms)
        if (self.rvec is None) != (self.tvec is None):
            raise CameraModelError("rvec and tvec: give both or neither")
        if self.rvec is not None:
            self.rvec = np.asarray(self.rvec, dtype=np.float64).reshape(3)
            self.tvec = np.asarray(self.tvec, dtype=np.float64).reshape(3)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height), the order OpenCV's functions take."""
        return self.image_width, self.image_height

    def project(
        self,
        points: np.ndarray,
        rvec: np.ndarray | None = None,
        tvec: np.ndarray | None = None,
    ) -> np.ndarray:
        """Project (N, 3) points, or (N, 2) playfield xy on z = 0, to (N, 2) distorted pixels.

        The pose defaults to the model's own playfield pose, else identity (camera frame).
        """
        pts = np.asarray(points, dtype=np.float64)
        pts = pts.reshape(-1, pts.shape[-1])
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        if pts.shape[1] != 3:
            raise ValueError(f"points must be (N, 2) or (N, 3), got shape {pts.shape}")
        if rvec is None:
            rvec = self.rvec if self.rvec is not None else np.zeros(3)
            tvec = self.tvec if self.tvec is not None else np.zeros(3)
        elif tvec is None:
            raise ValueError("give tvec with rvec")
        pixels, _ = cv2.projectPoints(
            pts,
            np.asarray(rvec, np.float64),
            np.asarray(tvec, np.float64),
            self.camera_matrix,
            self.distortion_coefficients,
        )
        return pixels.reshape(-1, 2)

    def undistort_points(self, pixels: np.ndarray, normalised: bool = False) -> np.ndarray:
        """Map (N, 2) distorted pixels to ideal pixels (same camera matrix) or normalised x/z, y/z.

        Iterates to convergence (``UNDISTORT_CRITERIA``), so it inverts ``project`` to ~1e-12 px.
        """
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        new_matrix = None if normalised else self.camera_matrix
        out = cv2.undistortPoints(
            pts,
            self.camera_matrix,
            self.distortion_coefficients,
            None,
            None,
            new_matrix,
            UNDISTORT_CRITERIA,
        )
        return out.reshape(-1, 2)

    def to_yaml(self) -> str:
        """The model as OpenCV FileStorage YAML text, with OpenCV's own key names."""
        flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
        fs = cv2.FileStorage("camera.yml", flags)
        self.write(fs)
        return fs.releaseAndGetString()

    def write(self, fs: cv2.FileStorage) -> None:
        """Write the model's keys into an open FileStorage (files that extend the model)."""
        fs.write("image_width", self.image_width)
        fs.write("image_height", self.image_height)
        fs.write("camera_matrix", self.camera_matrix)
        fs.write("distortion_coefficients", self.distortion_coefficients.reshape(1, -1))
        fs.write("rms", self.rms)
        if self.rvec is not None:
            fs.write("rvec", self.rvec.reshape(3, 1))
            fs.write("tvec", self.tvec.reshape(3, 1))

    def save(self, path: str | Path) -> None:
        """Write the YAML atomically: a reader sees the old model or the new one, never half."""
        text = self.to_yaml()

        def write(tmp: str) -> None:
            Path(tmp).write_text(text)

        atomic_write(Path(path), write)

    @classmethod
    def load(cls, path: str | Path) -> CameraModel:
        """Read a model written by ``save`` or by OpenCV's calibration samples."""
        path = Path(path)
        if not path.is_file():
            raise CameraModelError(f"{path}: no such camera model file")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        # A parse error surfaces as cv2.error, or as SystemError wrapping it from the constructor.
        except (cv2.error, SystemError) as exc:
            reason = " ".join(str(exc.__cause__ or exc).split())  # OpenCV's spans lines
            raise CameraModelError(f"{path}: not an OpenCV YAML/XML/JSON file ({reason})") from None
        if not fs.isOpened():
            raise CameraModelError(f"{path}: cannot be opened by cv2.FileStorage")
        try:
            return cls(
                image_width=_read_int(fs, path, "image_width"),
                image_height=_read_int(fs, path, "image_height"),
                camera_matrix=_read_mat(fs, path, "camera_matrix", (3, 3)),
                distortion_coefficients=_read_mat(fs, path, "distortion_coefficients", None),
                # OpenCV's samples name the RMS avg_reprojection_error.
                rms=_read_optional_real(fs, ("rms", "avg_reprojection_error")),
                rvec=_read_optional_mat(fs, path, "rvec"),
                tvec=_read_optional_mat(fs, path, "tvec"),
            )
        except CameraModelError as exc:
            if str(exc).startswith(str(path)):
                raise
            raise CameraModelError(f"{path}: {exc}") from None
        finally:
            fs.release()


def _node(fs: cv2.FileStorage, path: Path, key: str) -> cv2.FileNode:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        raise CameraModelError(f"{path}: missing key {key!r}")
    return node


def _read_int(fs: cv2.FileStorage, path: Path, key: str) -> int:
    node = _node(fs, path, key)
    value = node.real() if node.isReal() or node.isInt() else float("nan")
    if not np.isfinite(value) or value != int(value) or value <= 0:
        raise CameraModelError(f"{path}: key {key!r} must be a positive integer")
    return int(value)


def _read_mat(fs: cv2.FileStorage, path: Path, key: str, shape: tuple | None) -> np.ndarray:
    mat = _node(fs, path, key).mat()
    if mat is None:
        raise CameraModelError(f"{path}: key {key!r} is not an !!opencv-matrix")
    if shape is not None and mat.shape != shape:
        raise CameraModelError(f"{path}: key {key!r} must be {shape}, got {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise CameraModelError(f"{path}: key {key!r} holds non-finite values")
    return mat


def _read_optional_mat(fs: cv2.FileStorage, path: Path, key: str) -> np.ndarray | None:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        return None
    mat = _read_mat(fs, path, key, None)
    if mat.size != 3:
        raise CameraModelError(f"{path}: key {key!r} must hold 3 values, got {mat.size}")
    return mat


def _read_optional_real(fs: cv2.FileStorage, keys: tuple[str, ...]) -> float:
    for key in keys:
        node = fs.getNode(key)
        if not node.empty() and node.isReal():
            return node.real()
    return float("nan")
