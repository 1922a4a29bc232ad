"""Where a sphere's centre is in the image, given where its silhouette's centre is.

A sphere seen off the optical axis images as an ellipse whose centre lies further from the
axis than the image of the sphere's centre: the silhouette is a cone of half-angle
asin(R / D) around the line of sight, cut by the image plane obliquely. The tracker measures
the silhouette; the controller wants the ball's centre. For our wide-angle overhead camera
(f = 1865 px, 0.89 m above the table) the two differ by up to 0.2 px at the image's edges.

In the camera frame the cone is the conic X^T (C C^T - (|C|^2 - R^2) I) X = 0 of the sphere
with centre C and radius R; on the normalised image plane z = 1 its centre solves a 2x2
linear system. The sphere's centre lies on a known plane (a ball's centre on the plane one
radius above the playfield), so the centre whose silhouette centre is the measured one is
found by a fixed-point iteration from the measured ray.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.camera.mapping import PlayfieldMapping

_ITERATIONS = 3  # the offset is ~1e-4 of the ray: converged to ~1e-12 after three


def silhouette_centres(mapping: PlayfieldMapping, centres: np.ndarray, radius: float):
    """Normalised image points (N, 2) of the silhouette centres of spheres of ``radius``
    metres centred at camera-frame points ``centres`` (N, 3)."""
    c = np.asarray(centres, np.float64).reshape(-1, 3)
    k = (c * c).sum(axis=1) - radius * radius  # |C|^2 - R^2
    # The conic M = C C^T - k I; its centre solves M[:2, :2] (x, y) = -M[:2, 2].
    a, b, d = c[:, 0] ** 2 - k, c[:, 0] * c[:, 1], c[:, 1] ** 2 - k
    ex, ey = -c[:, 0] * c[:, 2], -c[:, 1] * c[:, 2]
    det = a * d - b * b
    return np.column_stack([(d * ex - b * ey) / det, (a * ey - b * ex) / det])


def centre_pixels(mapping: PlayfieldMapping, uv: np.ndarray, radius: float) -> np.ndarray:
    """Distorted pixels (N, 2) of the centres of spheres of ``radius`` metres whose centres
    lie on ``mapping``'s plane and whose silhouettes are centred at distorted pixels ``uv``."""
    cam = mapping.camera
    measured = cam.undistort_points(uv, normalised=True)
    _, _, normal, origin = mapping.plane_pose()
    ray = measured.copy()
    for _ in range(_ITERATIONS):
        rays = np.column_stack([ray, np.ones(len(ray))])
        centres = rays * ((normal @ origin) / (rays @ normal))[:, None]  # on the plane
        ray += measured - silhouette_centres(mapping, centres, radius)
    pixels, _ = cv2.projectPoints(
        np.column_stack([ray, np.ones(len(ray))]), np.zeros(3), np.zeros(3),
        cam.camera_matrix, cam.distortion_coefficients,
    )  # fmt: skip
    return pixels.reshape(-1, 2)
