"""A sphere's image centre from its silhouette's (pipeline.camera.sphere)."""

import cv2
import numpy as np
import pytest

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import overhead_camera
from pipeline.camera.sphere import centre_pixels, silhouette_centres
from pipeline.playfield import load_playfield


@pytest.fixture(scope="module")
def setup():
    pf = load_playfield("default")
    camera = overhead_camera(pf)
    r = pf.ball.radius
    return pf, camera, PlayfieldMapping.from_pose(camera).at_height(r), r


def _camera_frame(camera, xyz):
    rot, _ = cv2.Rodrigues(camera.rvec)
    return np.asarray(xyz, np.float64) @ rot.T + camera.tvec


def test_the_silhouette_centre_is_the_rasterised_silhouettes(setup):
    """The conic's centre against the centroid of the silhouette drawn ray by ray."""
    pf, camera, mapping, r = setup
    t = pf.table
    c = _camera_frame(camera, [t.x_min + 0.02, t.y_max - 0.02, r])  # a far corner
    centre = silhouette_centres(mapping, c[None], r)[0]
    ray = c[:2] / c[2]
    half = 1.5 * r / c[2]
    g = np.linspace(-half, half, 1201)
    x, y = np.meshgrid(ray[0] + g, ray[1] + g)
    d = np.stack([x, y, np.ones_like(x)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    perp2 = (c @ c) - (d @ c) ** 2
    inside = perp2 <= r * r  # the rays that meet the sphere
    drawn = np.array([x[inside].mean(), y[inside].mean()])
    offset = np.linalg.norm(centre - ray)
    assert offset > 1e-5  # off the axis the silhouette is centred further out...
    assert np.dot(centre - ray, ray) > 0
    assert np.linalg.norm(drawn - centre) < 0.02 * offset  # ...where the drawn one is


def test_centre_pixels_inverts_the_silhouette_offset(setup):
    pf, camera, mapping, r = setup
    t = pf.table
    xs = np.linspace(t.x_min + 0.02, t.x_max - 0.02, 5)
    ys = np.linspace(t.y_min + 0.02, t.y_max - 0.02, 7)
    xyz = np.array([(x, y, r) for x in xs for y in ys])
    truth = camera.project(xyz)
    sil = silhouette_centres(mapping, _camera_frame(camera, xyz), r)
    sil_px, _ = cv2.projectPoints(
        np.column_stack([sil, np.ones(len(sil))]),
        np.zeros(3),
        np.zeros(3),
        camera.camera_matrix,
        camera.distortion_coefficients,
    )
    sil_px = sil_px.reshape(-1, 2)
    shift = np.linalg.norm(sil_px - truth, axis=1)
    assert shift.max() > 0.1  # what the correction is for, in pixels at the corners
    assert np.abs(centre_pixels(mapping, sil_px, r) - truth).max() < 1e-6
