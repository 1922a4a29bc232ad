"""ArUco fiducials on the playfield: their layout, their corners, and the mapping they give.

Markers printed at known playfield positions are found in one frame (OpenCV 5 ArUco API,
``cv2.aruco.ArucoDetector``), their corners are undistorted with the camera model, and a
homography fit of those corners to the known corner positions gives the
:class:`~pipeline.camera.mapping.PlayfieldMapping` (thesis 4.2: points are corrected, never
frames). A playfield file may declare its ``fiducials``; otherwise :func:`default_layout`
places markers in the open areas of the lower playfield, clear of every wall and post.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.model import CameraModel
from pipeline.camera.overhead import lower_playfield_box
from pipeline.playfield import Fiducial, Playfield

DICTIONARY = "DICT_4X4_50"
DEFAULT_COUNT = 6
DEFAULT_SIZE = 0.03  # m: ~60 px at the thesis' 0.019 in/px, 10 px per marker cell
CLEARANCE = 0.006  # m of free playfield around a marker's quiet zone
MIN_MARKERS = 4  # 16 corners: enough for a homography with redundancy


class FiducialError(ValueError):
    """Markers missing from a frame or a layout that cannot work; the message says which."""


def dictionary() -> cv2.aruco.Dictionary:
    """The ArUco dictionary every playfield marker comes from."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))


def fiducials_of(pf: Playfield) -> list[Fiducial]:
    """The playfield's declared markers, or :func:`default_layout` when it declares none."""
    return list(pf.fiducials) if pf.fiducials else default_layout(pf)


def marker_corners(f: Fiducial) -> np.ndarray:
    """(4, 2) playfield corners of the black square in ArUco's order.

    ArUco returns top-left, top-right, bottom-right, bottom-left of the marker as printed;
    the print's top edge runs along ``angle_deg`` and its "up" is 90 degrees further (CCW),
    so seen from above the playfield (x right, y up) the marker reads unmirrored.
    """
    a = math.radians(f.angle_deg)
    ex = np.array([math.cos(a), math.sin(a)])
    ey = np.array([-math.sin(a), math.cos(a)])
    h = f.size / 2
    c = np.asarray(f.center, dtype=np.float64)
    return np.array(
        [c - h * ex + h * ey, c + h * ex + h * ey, c + h * ex - h * ey, c - h * ex - h * ey]
    )


def marker_image(marker_id: int, pixels: int) -> np.ndarray:
    """The black square of marker ``marker_id`` (with its one-cell black border), uint8."""
    return cv2.aruco.generateImageMarker(dictionary(), int(marker_id), int(pixels), borderBits=1)


def quiet_half_width(f: Fiducial) -> float:
    """Half the side of the white square a marker is printed on (one marker cell of margin)."""
    cells = dictionary().markerSize + 2
    return f.size / 2 * (1 + 2 / cells)


def default_layout(
    pf: Playfield, count: int = DEFAULT_COUNT, size: float = DEFAULT_SIZE
) -> list[Fiducial]:
    """``count`` markers spread over the lower playfield where nothing else is.

    Candidates on a 5 mm grid over :func:`~pipeline.camera.overhead.lower_playfield_box` are
    kept where the marker's white square clears every wall, sling, post, target and the
    flippers' sweep by ``CLEARANCE``; the first is the one nearest the lower left corner and
    each next one the candidate farthest from those chosen (spread points fit a homography
    best). Deterministic for a given playfield.
    """
    if count > len(dictionary().bytesList):
        raise FiducialError(
            f"{DICTIONARY} holds {len(dictionary().bytesList)} markers, not {count}"
        )
    x0, x1, y0, y1 = lower_playfield_box(pf)
    gx, gy = np.meshgrid(np.arange(x0, x1, 0.005), np.arange(y0, y1, 0.005))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    reach = size / 2 * (1 + 2 / (dictionary().markerSize + 2)) * math.sqrt(2) + CLEARANCE
    free = _clearance(pf, pts) >= reach
    # Whole markers inside the box the overhead camera is aimed at.
    inside = (
        (pts[:, 0] - reach >= x0)
        & (pts[:, 0] + reach <= x1)
        & (pts[:, 1] - reach >= y0)
        & (pts[:, 1] + reach <= y1)
    )
    cand = pts[free & inside]
    if len(cand) < count:
        raise FiducialError(
            f"{pf.name}: room for only {len(cand)} markers of {size} m on the lower playfield; "
            "declare `fiducials` in the playfield file or use smaller markers"
        )
    chosen = [int(np.argmin(np.hypot(cand[:, 0] - x0, cand[:, 1] - y0)))]
    dist = np.hypot(*(cand - cand[chosen[0]]).T)
    while len(chosen) < count:
        k = int(np.argmax(dist))
        if dist[k] < 2 * reach:
            raise FiducialError(f"{pf.name}: cannot fit {count} non-overlapping markers")
        chosen.append(k)
        dist = np.minimum(dist, np.hypot(*(cand - cand[k]).T))
    return [
        Fiducial(id=i, center=(round(float(cand[k, 0]), 4), round(float(cand[k, 1]), 4)), size=size)
        for i, k in enumerate(chosen)
    ]


def _clearance(pf: Playfield, pts: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the nearest solid element of the playfield."""
    px, py = pts[:, 0], pts[:, 1]
    d = np.full(len(pts), np.inf)
    walls = list(pf.walls) + [w for r in pf.ramps.values() for w in r.walls]
    for w in walls:
        for a, b in zip(w.points[:-1], w.points[1:], strict=True):
            d = np.minimum(d, _seg(px, py, a, b) - w.thickness / 2)
    for g in pf.gates:
        d = np.minimum(d, _seg(px, py, *g.points))
    for s in pf.slingshots:
        p = s.points
        for a, b in zip(p, p[1:] + p[:1], strict=True):
            d = np.minimum(d, _seg(px, py, a, b))
        d[_in_triangle(px, py, p)] = -1.0
    for b in pf.bumpers:
        d = np.minimum(d, np.hypot(px - b.center[0], py - b.center[1]) - 1.3 * b.radius)
    for t in pf.targets.values():
        f = math.radians(t.facing_deg)
        ex, ey = -math.sin(f) * t.width / 2, math.cos(f) * t.width / 2
        a = (t.center[0] - ex, t.center[1] - ey)
        b = (t.center[0] + ex, t.center[1] + ey)
        d = np.minimum(d, _seg(px, py, a, b) - 0.01)
    for f in pf.flippers.values():  # the whole disc it can sweep
        reach = f.length + f.base_radius
        d = np.minimum(d, np.hypot(px - f.pivot[0], py - f.pivot[1]) - reach)
    for r in pf.ramps.values():
        for p in r.drop_points.values():
            d = np.minimum(d, np.hypot(px - p[0], py - p[1]) - pf.ball.radius)
    lane = pf.plunger
    d = np.minimum(
        d, np.abs(px - lane.ball_rest[0]) - lane.lane_width / 2
    )  # the shooter lane: a ball flies over it
    return d


def _seg(px, py, a, b):
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    ll = dx * dx + dy * dy
    h = np.clip(((px - ax) * dx + (py - ay) * dy) / ll, 0.0, 1.0) if ll > 0 else 0.0
    return np.hypot(px - ax - h * dx, py - ay - h * dy)


def _in_triangle(px, py, p):
    def side(a, b):
        return (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])

    s = [side(p[0], p[1]), side(p[1], p[2]), side(p[2], p[0])]
    return ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))


def detect_markers(image: np.ndarray) -> dict[int, np.ndarray]:
    """Marker id -> (4, 2) float64 distorted pixel corners (ArUco order) found in a frame."""
    if image is None or getattr(image, "size", 0) == 0:
        raise FiducialError("empty image: no frame to find markers in")
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    params = cv2.aruco.DetectorParameters()
    # Sub-pixel corners: the mapping is only as good as these (~0.1 px instead of ~0.5).
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    detector = cv2.aruco.ArucoDetector(dictionary(), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return {}
    found: dict[int, np.ndarray] = {}
    for c, i in zip(corners, np.asarray(ids).reshape(-1), strict=True):
        found.setdefault(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
    return found


def find_mapping(
    image: np.ndarray,
    camera: CameraModel,
    pf: Playfield | list[Fiducial],
    min_markers: int = MIN_MARKERS,
) -> PlayfieldMapping:
    """The playfield mapping from the fiducials visible in ``image`` (distorted BGR or gray).

    Raises :class:`FiducialError` naming how many markers were found and which are missing
    when fewer than ``min_markers`` of the layout are visible.
    """
    layout = fiducials_of(pf) if isinstance(pf, Playfield) else list(pf)
    if not layout:
        raise FiducialError("no fiducials in the layout: nothing to look for")
    if image is not None and getattr(image, "shape", None) is not None and image.size:
        h, w = image.shape[:2]
        if (w, h) != camera.image_size:
            raise FiducialError(
                f"image is {w}x{h} but the camera model is {camera.image_width}x"
                f"{camera.image_height}: calibrate at the size the camera delivers"
            )
    found = detect_markers(image)
    wanted = {f.id: f for f in layout}
    used = [i for i in sorted(found) if i in wanted]
    if len(used) < min_markers:
        missing = sorted(set(wanted) - set(used))
        strangers = sorted(set(found) - set(wanted))
        extra = f"; ids not in the layout: {strangers}" if strangers else ""
        raise FiducialError(
            f"found {len(used)} of {len(wanted)} playfield markers ({DICTIONARY}, ids {used}), "
            f"need >= {min_markers}; missing ids {missing}{extra}. Check that the markers are "
            "uncovered, lit and inside the image"
        )
    pixels = np.vstack([found[i] for i in used])
    xy = np.vstack([marker_corners(wanted[i]) for i in used])
    return PlayfieldMapping.from_correspondences(camera, pixels, xy)
