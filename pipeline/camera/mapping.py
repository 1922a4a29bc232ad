"""Pixels <-> playfield coordinates: point undistortion, then a plane homography.

The thesis corrects points, never whole frames (section 4.2): a detected centroid in the raw,
distorted image is undistorted with the camera model to an ideal (pinhole) pixel, and a 3x3
homography maps ideal pixels onto the playfield plane (z = 0 of the playfield frame, metres).
The homography comes either exactly from the camera's playfield pose (``from_pose``) or from
point pairs (``from_correspondences``): fiducial corners found in a frame
(``pipeline.camera.fiducials``) or points a user picked (``pipeline.camera.points``). A mapping
may carry the pixel polygon of the playfield (``mask_polygon``), the tracker's fixed mask on a
machine that has no playfield file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera.model import CameraModel, CameraModelError
from pipeline.io import atomic_write

HOMOGRAPHY_KEY = "playfield_homography"  # ideal pixel (u, v, 1) -> playfield (x, y, 1)
MASK_KEY = "playfield_mask_polygon"  # (N, 2) distorted pixels (u, v) around the playfield


class MappingError(ValueError):
    """A mapping that cannot be built or a file that cannot be read; the message says why."""


@dataclass
class PlayfieldMapping:
    """Distorted pixels (u, v) <-> playfield (x, y) metres for one camera and one playfield.

    ``homography`` maps *ideal* (undistorted) pixels to the playfield plane; distortion is
    handled per point by ``camera``. ``fit_rms_m`` is the residual of the fit it came from
    (0 for ``from_pose``, NaN when unknown). ``mask_polygon`` (N, 2) distorted pixels, or
    None: where the ball may be, drawn by the user (``rig map --mask-polygon``).
    """

    camera: CameraModel
    homography: np.ndarray
    fit_rms_m: float = float("nan")
    mask_polygon: np.ndarray | None = None

    def __post_init__(self) -> None:
        h = np.asarray(self.homography, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            raise MappingError(f"homography must be a finite 3x3 matrix, got shape {h.shape}")
        if abs(np.linalg.det(h)) < 1e-300 or abs(h[2, 2]) < 1e-300:
            raise MappingError("homography is singular: the points it came from are degenerate")
        self.homography = h / h[2, 2]
        self._inverse = np.linalg.inv(self.homography)
        self._rows = self.homography.tolist()  # (Python floats: point_to_playfield)
        self.fit_rms_m = float(self.fit_rms_m)
        if self.mask_polygon is not None:
            poly = np.asarray(self.mask_polygon, dtype=np.float64)
            if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
                raise MappingError(f"mask polygon must be (N >= 3, 2) pixels, got {poly.shape}")
            if not np.all(np.isfinite(poly)):
                raise MappingError("mask polygon holds non-finite pixels")
            self.mask_polygon = poly

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def from_pose(cls, camera: CameraModel) -> PlayfieldMapping:
        """The exact mapping from the camera's playfield pose (rvec, tvec).

        A playfield point p = (x, y, 0) lands at ideal pixel K (R p + t) = K [r1 r2 t] (x, y, 1),
        so the ideal-pixel -> playfield homography is the inverse of K [r1 r2 t].
        """
        if camera.rvec is None or camera.tvec is None:
            raise MappingError(
                "camera model has no playfield pose (rvec/tvec): use fiducials "
                "(pipeline.camera.fiducials.find_mapping) or give a posed model"
            )
        r, _ = cv2.Rodrigues(camera.rvec)
        plane_to_ideal = camera.camera_matrix @ np.column_stack([r[:, 0], r[:, 1], camera.tvec])
        return cls(camera, np.linalg.inv(plane_to_ideal), fit_rms_m=0.0)

    @classmethod
    def from_correspondences(
        cls, camera: CameraModel, pixels: np.ndarray, playfield_xy: np.ndarray
    ) -> PlayfieldMapping:
        """Fit the mapping to (N, 2) *distorted* pixels and their (N, 2) playfield points.

        Pixels are undistorted first, so the fit is a plain least-squares homography
        (:func:`fit_homography`; no RANSAC: fiducial corners are sub-pixel and outlier-free).
        """
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        xy = np.asarray(playfield_xy, dtype=np.float64).reshape(-1, 2)
        if len(px) != len(xy):
            raise MappingError(f"{len(px)} pixels but {len(xy)} playfield points: give pairs")
        if len(px) < 4:
            raise MappingError(f"a homography needs >= 4 point pairs, got {len(px)}")
        ideal = camera.undistort_points(px)
        mapping = cls(camera, fit_homography(ideal, xy))
        residual = mapping._apply(mapping.homography, ideal) - xy
        mapping.fit_rms_m = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
        return mapping

    def at_height(self, height: float) -> PlayfieldMapping:
        """The mapping onto the plane ``height`` metres above the playfield (z towards the camera).

        A ball's image centre is that of its centre, one radius above the playfield: map a
        ball centroid with ``at_height(ball_radius)``, or it lands up to ~1 cm off near the
        image edges (parallax). The pose is recovered from the homography and the camera
        matrix: inv(H) = s K [r1 r2 t], and the plane z = h has K [r1 r2 (t + h r3)].
        """
        r1, r2, r3, t = self._pose()
        k = self.camera.camera_matrix
        plane_to_ideal = k @ np.column_stack([r1, r2, t + float(height) * r3])
        return PlayfieldMapping(
            self.camera, np.linalg.inv(plane_to_ideal), self.fit_rms_m, self.mask_polygon
        )

    def nadir(self) -> tuple[float, float]:
        """The playfield point straight below the camera's centre (x, y metres).

        Seen from there a ball is seen from straight above; elsewhere from the side, which
        the tracker's centre correction (``pipeline.vision.rim_bias``) grows with.
        """
        r1, r2, r3, t = self._pose()
        centre = -np.column_stack([r1, r2, r3]).T @ t  # the camera in playfield coordinates
        return float(centre[0]), float(centre[1])

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of the playfield plane in the camera frame, from the homography: a
        playfield point p (z towards the camera) is at R p + t in camera coordinates
        (OpenCV's rvec/tvec, R as a matrix), R the nearest rotation (a fitted homography
        leaves r1 and r2 slightly off orthogonal)."""
        r1, r2, r3, t = self._pose()
        u, _, vt = np.linalg.svd(np.column_stack([r1, r2, r3]))
        return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt, t

    def _pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(r1, r2, r3, t) of the plane's pose, from the homography and the camera matrix:
        inv(H) = s K [r1 r2 t] (r3 = r1 x r2, towards the camera)."""
        m = np.linalg.inv(self.camera.camera_matrix) @ self._inverse
        scale = (np.linalg.norm(m[:, 0]) + np.linalg.norm(m[:, 1])) / 2
        if m[2, 2] < 0:  # the playfield lies in front of the camera: t_z > 0
            scale = -scale
        r1, r2, t = m[:, 0] / scale, m[:, 1] / scale, m[:, 2] / scale
        r3 = np.cross(r1, r2)
        return r1, r2, r3 / np.linalg.norm(r3), t

    # -- use ------------------------------------------------------------------------------

    def to_playfield(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels -> (N, 2) playfield x, y in metres."""
        return self._apply(self.homography, self.camera.undistort_points(_points(uv, "uv")))

    def point_to_playfield(self, u: float, v: float) -> tuple[float, float]:
        """One distorted pixel -> playfield (x, y) metres: :meth:`to_playfield` for the
        tracker's one centroid a frame, without its array handling (most of its cost)."""
        iu, iv = self.camera.undistort_points(np.array(((u, v),), np.float64))[0].tolist()
        h = self._rows
        w = h[2][0] * iu + h[2][1] * iv + h[2][2]
        return (h[0][0] * iu + h[0][1] * iv + h[0][2]) / w, (
            h[1][0] * iu + h[1][1] * iv + h[1][2]
        ) / w

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) playfield x, y in metres -> (N, 2) distorted pixels."""
        ideal = self._apply(self._inverse, _points(xy, "xy"))
        # Ideal pixel -> normalised ray (x/z, y/z, 1), then distort it with an identity pose.
        k = self.camera.camera_matrix
        rays = np.column_stack(
            [
                (ideal[:, 0] - k[0, 2]) / k[0, 0],
                (ideal[:, 1] - k[1, 2]) / k[1, 1],
                np.ones(len(ideal)),
            ]
        )
        rays[:, 0] -= rays[:, 1] * k[0, 1] / k[0, 0]  # skew, zero for every model we make
        return self.camera.project(rays, np.zeros(3), np.zeros(3))

    def pixel_residuals(self, pixels: np.ndarray, playfield_xy: np.ndarray) -> np.ndarray:
        """(N,) distances in px between ``pixels`` and where ``playfield_xy`` reproject:
        the reprojection error of a fit's points, in the unit they were picked in."""
        return np.linalg.norm(self.to_pixels(playfield_xy) - _points(pixels, "pixels"), axis=1)

    def mirrored_at(self, xy: np.ndarray) -> np.ndarray:
        """(N,) True where the mapping sees the playfield mirrored or from behind at ``xy``.

        A camera above the playfield (z towards it) images x right, y up with the opposite
        handedness of u right, v down: the Jacobian of playfield -> ideal pixel has a
        negative determinant. It is det(inv H) / w^3 for w the homogeneous scale at the
        point, so a positive one means swapped axes, corners in the wrong order, a mirrored
        video, or points on both sides of the horizon.
        """
        pts = _points(xy, "xy")
        w = np.column_stack([pts, np.ones(len(pts))]) @ self._inverse[2]
        return np.linalg.det(self._inverse) / w**3 >= 0

    def scale_m_per_px(self, xy: tuple[float, float]) -> float:
        """Playfield metres per distorted pixel at ``xy`` (geometric mean of both axes)."""
        p = np.asarray(xy, dtype=np.float64).reshape(1, 2)
        eps = 1e-3
        pts = self.to_pixels(np.vstack([p, p + [eps, 0.0], p + [0.0, eps]]))
        du = np.linalg.norm(pts[1] - pts[0])
        dv = np.linalg.norm(pts[2] - pts[0])
        return eps / float(np.sqrt(du * dv))

    @staticmethod
    def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
        q = np.column_stack([pts, np.ones(len(pts))]) @ h.T
        return q[:, :2] / q[:, 2:3]

    # -- files ----------------------------------------------------------------------------

    def to_yaml(self) -> str:
        """OpenCV FileStorage YAML: the camera model's keys plus ``playfield_homography``."""
        flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
        fs = cv2.FileStorage("mapping.yml", flags)
        self.camera.write(fs)
        fs.write(HOMOGRAPHY_KEY, self.homography)
        fs.write("fit_rms_m", self.fit_rms_m)
        if self.mask_polygon is not None:
            fs.write(MASK_KEY, self.mask_polygon)
        return fs.releaseAndGetString()

    def save(self, path: str | Path) -> None:
        """Write the YAML atomically (a reader sees the old file or the new one)."""
        text = self.to_yaml()
        atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))

    @classmethod
    def load(cls, path: str | Path) -> PlayfieldMapping:
        """Read a file written by ``save``; a bad file raises MappingError naming what is wrong."""
        path = Path(path)
        try:
            camera = CameraModel.load(path)
        except CameraModelError as exc:
            raise MappingError(f"{exc} (a mapping file holds a camera model)") from None
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        try:
            node = fs.getNode(HOMOGRAPHY_KEY)
            if node.empty() or node.isNone():
                raise MappingError(
                    f"{path}: missing key {HOMOGRAPHY_KEY!r}: this is a camera model, not a "
                    "playfield mapping (build one with PlayfieldMapping.from_pose or fiducials)"
                )
            h = node.mat() if node.isMap() else None
            if h is None or h.shape != (3, 3):
                shape = None if h is None else h.shape
                raise MappingError(
                    f"{path}: key {HOMOGRAPHY_KEY!r} must be a 3x3 matrix, got {shape}"
                )
            rms_node = fs.getNode("fit_rms_m")
            rms = rms_node.real() if not rms_node.empty() and rms_node.isReal() else float("nan")
            mask_node = fs.getNode(MASK_KEY)
            polygon = None
            if not mask_node.empty() and not mask_node.isNone():
                polygon = mask_node.mat() if mask_node.isMap() else None
                if polygon is None:
                    raise MappingError(f"{path}: key {MASK_KEY!r} must be an (N, 2) matrix")
        finally:
            fs.release()
        try:
            return cls(camera, h, fit_rms_m=rms, mask_polygon=polygon)
        except MappingError as exc:
            raise MappingError(f"{path}: {exc}") from None


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """3x3 homography with dst ~ H src: the DLT on Hartley-normalised points, in float64.

    cv2.findHomography leaves ~1e-4 px of error on exact data; this solves it to ~1e-12.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    ts, td = _normaliser(src), _normaliser(dst)
    a = PlayfieldMapping._apply(ts, src)
    b = PlayfieldMapping._apply(td, dst)
    n = len(a)
    rows = np.zeros((2 * n, 9))
    one = np.ones(n)
    rows[0::2, 0:3] = np.column_stack([a, one])
    rows[0::2, 6:9] = -b[:, 0:1] * np.column_stack([a, one])
    rows[1::2, 3:6] = np.column_stack([a, one])
    rows[1::2, 6:9] = -b[:, 1:2] * np.column_stack([a, one])
    _, sing, vt = np.linalg.svd(rows)
    # A second zero singular value: the points do not pin the plane down (collinear, repeated).
    if sing[-2] < 1e-9 * sing[0]:
        raise MappingError("no unique homography fits these points (collinear or repeated?)")
    h = np.linalg.inv(td) @ vt[-1].reshape(3, 3) @ ts
    return h / h[2, 2]


def _normaliser(pts: np.ndarray) -> np.ndarray:
    """Similarity moving the points' centroid to 0 and their mean distance to sqrt(2)."""
    c = pts.mean(axis=0)
    d = np.mean(np.linalg.norm(pts - c, axis=1))
    if d <= 0:
        raise MappingError("all points coincide: no homography")
    s = np.sqrt(2) / d
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _points(a: np.ndarray, name: str) -> np.ndarray:
    pts = np.asarray(a, dtype=np.float64)
    if pts.ndim == 1 and pts.size == 2:
        pts = pts.reshape(1, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must be (N, 2), got shape {pts.shape}")
    return pts
