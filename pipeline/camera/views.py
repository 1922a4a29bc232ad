"""Synthetic views of a ChArUco board: what a known camera sees of it at random poses.

Every output pixel is undistorted to a ray, the ray meets the board plane, and the board
image is sampled there (cv2.remap): exact ground truth with the camera's own distortion, for
the ``calibrate`` stage's default input and for tests.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.camera.charuco import BoardSpec, board_image
from pipeline.camera.model import CameraModel


def board_views(
    spec: BoardSpec,
    camera: CameraModel,
    count: int,
    seed: int,
    distance: tuple[float, float] = (0.38, 0.5),
) -> list[tuple[str, np.ndarray]]:
    """``count`` views ``(name, gray image)`` of the printed board seen by ``camera`` at
    random poses from generator ``seed``, the board ``distance`` metres away."""
    # The print is finer than its projection (~55 px per square): blur it first, or remap's
    # point sampling aliases and biases the corners by tenths of a pixel.
    px = 100
    image, margin = board_image(spec, px)
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    scale = px / spec.square_length
    w, h = camera.image_size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = camera.undistort_points(np.column_stack([u.ravel(), v.ravel()]), normalised=True)
    rays = np.column_stack([rays, np.ones(len(rays))])
    centre = np.array([spec.squares_x, spec.squares_y, 0.0]) * spec.square_length / 2
    rng = np.random.default_rng(seed)
    views = []
    for k in range(count):
        # Tilts of 20-43 degrees either way: frontal views leave the focal length unresolved.
        tilt = rng.uniform(0.35, 0.75, 2) * rng.choice([-1, 1], 2)
        r, _ = cv2.Rodrigues(np.array([tilt[0], tilt[1], rng.uniform(-0.3, 0.3)]))
        where = [rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(*distance)]
        tvec = np.array(where) - r @ centre
        # Board point p: r p + t = s ray with p_z = 0, so s = (r^T t)_z / (r^T ray)_z.
        s = (r.T @ tvec)[2] / (rays @ r[:, 2])
        board_xy = (s[:, None] * rays - tvec) @ r
        # generateImage puts object point (0, 0) on the outer edge of pixel `margin`.
        map_x = (board_xy[:, 0] * scale + margin - 0.5).reshape(h, w).astype(np.float32)
        map_y = (board_xy[:, 1] * scale + margin - 0.5).reshape(h, w).astype(np.float32)
        behind = (s <= 0).reshape(h, w)
        map_x[behind] = map_y[behind] = -1.0
        view = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderValue=100)
        views.append((f"synthetic_{k}", view))
    return views
