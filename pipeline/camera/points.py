"""A playfield mapping from points a person picked: pixel <-> playfield pairs or four corners.

A machine without the project's ArUco fiducials still has points whose place on the playfield
is known (post centres, insert tips, the flipper pivots, the playfield's corners). A points
file pairs each one's pixel with its playfield position; :func:`fit_points` checks the pairs
and fits them through the same :meth:`PlayfieldMapping.from_correspondences` the fiducial
corners use (undistorted by the camera model, then the plane homography). Without a
calibrated model, :func:`assumed_camera` stands in: no distortion (lens distortion is then
ignored) and a phone's focal length, which only the ball's parallax correction uses.

Points files (YAML or JSON; a ``.csv`` is CSV):

- ``- {px: [u, v], xy: [x, y]}``: one entry a point, x, y in metres in the playfield frame
  (origin at the left flipper pivot, x right, y up the playfield), or ``xy_in`` in inches;
- ``{corners: [[u, v] x 4], size: [W, H]}`` (or ``size_in``): the playfield's corners,
  see :func:`corner_points`;
- CSV with the header ``u,v,x,y`` (or ``u,v,x_in,y_in``).

A mask polygon file (``rig map --mask-polygon``, ``rig track-eval --mask``) is a YAML/JSON
list of ``[u, v]`` pixel points: :func:`load_polygon`.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pipeline.camera.mapping import MappingError, PlayfieldMapping
from pipeline.camera.model import CameraModel

INCH = 0.0254
MIN_POINTS = 4  # a homography has 8 degrees of freedom: 4 pairs fix it
# A person clicks points to ~1 px; an uncalibrated wide lens adds ~6 px RMS at 1024 px wide
# (the thesis' 8.5 mm lens). An RMS over this fraction of the image diagonal means a point is
# wrong (a typo, swapped x/y, the wrong post) or the lens needs its `rig calibrate` model.
MAX_RMS_PER_DIAGONAL = 0.01
SAME_PX = 0.5  # px: two points closer than this are one point given twice
SAME_M = 0.001  # m: likewise on the playfield
# Points whose spread off their best line is under this fraction of their extent along it
# are collinear: the homography across that line is then guessed, not measured.
COLLINEAR = 0.01
# A phone's main camera (26 mm equivalent, ~79 deg diagonal): f ~ 0.6 x the image diagonal.
ASSUMED_FOCAL_PER_DIAGONAL = 0.6
CORNER_NAMES = ("bottom-left", "bottom-right", "top-right", "top-left")


class PointsError(ValueError):
    """A points, corners or polygon input that cannot give a mapping; the message names the
    file (or flag) and the point."""


@dataclass
class Correspondences:
    """(N, 2) distorted ``pixels`` and their (N, 2) ``playfield`` points (m), from ``source``
    (a file or flag, for messages); ``names`` says which point is which ("point 3")."""

    pixels: np.ndarray
    playfield: np.ndarray
    source: str
    names: list[str]


@dataclass
class PointsFit:
    """A mapping fitted to points and how well it fits them."""

    mapping: PlayfieldMapping
    rms_px: float  # reprojection error of the points, px
    rms_m: float  # the same on the playfield, m
    exact: bool  # 4 points fit exactly: the RMS checks nothing


# -- reading --------------------------------------------------------------------------------


def load_points(path: str | Path) -> Correspondences:
    """The pairs (or corners) of a points file; a PointsError names the file and the entry."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return _load_csv(path)
    raw = _read_yaml(path, "points file")
    if isinstance(raw, dict):
        return _corners_entry(raw, str(path))
    if not isinstance(raw, list):
        raise PointsError(
            f"{path}: must be a list of {{px: [u, v], xy: [x, y]}} or a mapping with "
            f"'corners' and 'size', got a {type(raw).__name__}"
        )
    pixels, xy = [], []
    for i, entry in enumerate(raw, 1):
        where = f"{path}: point {i}"
        if not isinstance(entry, dict):
            raise PointsError(f"{where}: must be {{px: [u, v], xy: [x, y]}}, got {entry!r}")
        unknown = sorted(set(entry) - {"px", "xy", "xy_in"})
        if unknown:
            raise PointsError(f"{where}: unknown key(s) {unknown}; the keys are px, xy, xy_in")
        if "px" not in entry:
            raise PointsError(f"{where}: no 'px: [u, v]' (its pixel)")
        if ("xy" in entry) == ("xy_in" in entry):
            raise PointsError(f"{where}: give one of 'xy: [x, y]' (m) or 'xy_in' (inches)")
        pixels.append(_pair(entry["px"], f"{where}: px"))
        if "xy" in entry:
            xy.append(_pair(entry["xy"], f"{where}: xy"))
        else:
            xy.append(tuple(INCH * c for c in _pair(entry["xy_in"], f"{where}: xy_in")))
    return Correspondences(
        np.array(pixels, np.float64).reshape(-1, 2),
        np.array(xy, np.float64).reshape(-1, 2),
        str(path),
        [f"point {i}" for i in range(1, len(pixels) + 1)],
    )


def _load_csv(path: Path) -> Correspondences:
    text = _read_text(path, "points file")
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    if not rows:
        raise PointsError(f"{path}: empty; the first line is the header u,v,x,y (or x_in,y_in)")
    header = [h.strip() for h in rows[0]]
    forms = {("u", "v", "x", "y"): 1.0, ("u", "v", "x_in", "y_in"): INCH}
    cols = next((c for c in forms if sorted(header) == sorted(c)), None)
    if cols is None:
        raise PointsError(f"{path}: header is {header}; it must be u,v,x,y or u,v,x_in,y_in")
    scale = forms[cols]
    at = [header.index(c) for c in cols]
    pixels, xy = [], []
    for i, row in enumerate(rows[1:], 1):
        where = f"{path}: point {i} (line {i + 1})"
        if len(row) != len(header):
            raise PointsError(f"{where}: {len(row)} values, the header has {len(header)}")
        u, v, x, y = (_number(row[k].strip(), where) for k in at)
        pixels.append((u, v))
        xy.append((scale * x, scale * y))
    return Correspondences(
        np.array(pixels, np.float64).reshape(-1, 2),
        np.array(xy, np.float64).reshape(-1, 2),
        str(path),
        [f"point {i}" for i in range(1, len(pixels) + 1)],
    )


def _corners_entry(raw: dict, source: str) -> Correspondences:
    unknown = sorted(set(raw) - {"corners", "size", "size_in"})
    if unknown:
        raise PointsError(
            f"{source}: unknown key(s) {unknown}; the keys are corners, size, size_in"
        )
    if "corners" not in raw or ("size" in raw) == ("size_in" in raw):
        raise PointsError(
            f"{source}: a corners file has 'corners: [[u, v] x 4]' and one of 'size: [W, H]' "
            "(m) or 'size_in' (inches)"
        )
    corners = raw["corners"]
    if not isinstance(corners, list) or len(corners) != 4:
        raise PointsError(
            f"{source}: corners must be 4 [u, v] pixels ({', '.join(CORNER_NAMES)}), "
            f"got {corners!r}"
        )
    px = [_pair(c, f"{source}: corner {n}") for c, n in zip(corners, CORNER_NAMES, strict=True)]
    key = "size" if "size" in raw else "size_in"
    w, h = _pair(raw[key], f"{source}: {key}")
    scale = 1.0 if key == "size" else INCH
    return corner_points(np.array(px), (scale * w, scale * h), source)


def corner_points(corners: np.ndarray, size: tuple[float, float], source: str) -> Correspondences:
    """The playfield's four corners (4, 2) in pixels, in the order of ``CORNER_NAMES``, and its
    ``size`` (width, height) in metres as point pairs.

    Seen by the player: bottom-left is the left end of the playfield's edge nearest the
    player (below the left outlane), bottom-right the right end of that edge, top-right and
    top-left the far edge's ends (behind them the backbox). With only the corners known, the
    playfield frame's origin is the bottom-left corner (not the left flipper pivot): x runs
    0..W along the bottom edge to the right, y 0..H up the playfield.
    """
    w, h = (float(v) for v in size)
    if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
        raise PointsError(f"{source}: size must be two lengths > 0, got {w} x {h}")
    xy = np.array([(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)])
    return Correspondences(
        np.asarray(corners, np.float64).reshape(4, 2), xy, source, list(CORNER_NAMES)
    )


def parse_corners(text: str, flag: str = "--corners") -> np.ndarray:
    """'u0,v0,u1,v1,u2,v2,u3,v3' -> (4, 2) pixels (order: ``CORNER_NAMES``)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 8:
        raise PointsError(
            f"{flag}: give 8 numbers u0,v0,...,u3,v3 ({', '.join(CORNER_NAMES)}), got {len(parts)}"
        )
    values = [_number(p, flag) for p in parts]
    return np.array(values, np.float64).reshape(4, 2)


def parse_size(text: str, flag: str = "--size") -> tuple[float, float]:
    """'0.51x1.07' (metres) or '20.25x42in' (inches) -> (width, height) metres."""
    body, scale = (text[:-2], INCH) if text.lower().endswith("in") else (text, 1.0)
    parts = body.lower().split("x")
    if len(parts) != 2:
        raise PointsError(f"{flag}: must look like 0.51x1.07 (m) or 20.25x42in, got {text!r}")
    w, h = (_number(p.strip(), flag) for p in parts)
    if w <= 0 or h <= 0:
        raise PointsError(f"{flag}: width and height must be > 0, got {text!r}")
    return scale * w, scale * h


def load_polygon(path: str | Path, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """The (N, 2) pixel polygon of a YAML/JSON list of [u, v] points: >= 3 finite points,
    inside the ``image_size`` (W, H) when given, enclosing some area."""
    path = Path(path)
    raw = _read_yaml(path, "mask polygon file")
    if not isinstance(raw, list):
        raise PointsError(f"{path}: a mask polygon is a list of [u, v] pixels, got {raw!r:.60}")
    pts = np.array(
        [_pair(p, f"{path}: point {i}") for i, p in enumerate(raw, 1)], np.float64
    ).reshape(-1, 2)
    if len(pts) < 3:
        raise PointsError(f"{path}: {len(pts)} point(s); a polygon needs at least 3")
    if image_size is not None:
        # A pixel of slack, as `rig track-eval --mask` allows: a vertex on the frame's edge.
        names = [f"point {i}" for i in range(1, len(pts) + 1)]
        _inside(pts, names, str(path), image_size, slack=1.0)
    u, v = pts[:, 0], pts[:, 1]
    area = 0.5 * abs(float(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1))))
    if area < 1.0:
        raise PointsError(f"{path}: the polygon encloses no area (its points lie on a line)")
    return pts


def _read_text(path: Path, what: str) -> str:
    if path.is_dir():
        raise PointsError(f"{path}: is a folder, not a {what}")
    try:
        return path.read_text()
    except FileNotFoundError:
        raise PointsError(f"{path}: no such {what}") from None
    except UnicodeDecodeError:
        raise PointsError(f"{path}: not a text file (a {what} is YAML, JSON or CSV)") from None
    except OSError as e:
        raise PointsError(f"{path}: cannot read the {what}: {e.strerror}") from None


def _read_yaml(path: Path, what: str):
    text = _read_text(path, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise PointsError(f"{path}: not valid YAML/JSON: {str(e).splitlines()[0]}") from None


def _number(value, where: str) -> float:
    # bool is an int to Python; `yes` in YAML is no coordinate.
    if isinstance(value, bool):
        raise PointsError(f"{where}: {value!r} is not a number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PointsError(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise PointsError(f"{where}: {value!r} is not finite")
    return x


def _pair(value, where: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise PointsError(f"{where}: must be two numbers [a, b], got {value!r}")
    return _number(value[0], where), _number(value[1], where)


# -- checking and fitting -------------------------------------------------------------------


def assumed_camera(image_size: tuple[int, int]) -> CameraModel:
    """A camera model for a camera nobody calibrated: square pixels, the principal point at
    the image centre, no distortion, f = ``ASSUMED_FOCAL_PER_DIAGONAL`` x the diagonal.

    Pixels then map through the plain homography (lens distortion ignored); the focal
    length matters only where the mapping recovers the camera's pose (the ball's parallax,
    ``PlayfieldMapping.at_height``).
    """
    w, h = (int(v) for v in image_size)
    f = ASSUMED_FOCAL_PER_DIAGONAL * math.hypot(w, h)
    k = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    return CameraModel(w, h, k, np.zeros(5))


def check_points(c: Correspondences, image_size: tuple[int, int]) -> None:
    """Refuse pairs that cannot pin a homography down: fewer than ``MIN_POINTS``, a pixel
    outside the image, a point given twice, or points (or all but one) on one line."""
    n = len(c.pixels)
    if n < MIN_POINTS:
        raise PointsError(
            f"{c.source}: {n} point(s); a homography needs >= {MIN_POINTS} pixel <-> playfield "
            "pairs (with 6 or more, spread over the playfield, the fit checks them)"
        )
    _inside(c.pixels, c.names, c.source, image_size)
    same = ((c.pixels, SAME_PX, "px", "pixel"), (c.playfield, SAME_M, "m", "xy"))
    for pts, tol, unit, what in same:
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        i, j = np.nonzero(np.triu(d < tol, 1))
        if len(i):
            raise PointsError(
                f"{c.source}: {c.names[j[0]]} has the same {what} as {c.names[i[0]]} "
                f"(within {tol} {unit}): each point once, please"
            )
    for pts, space in ((c.pixels, "in the image"), (c.playfield, "on the playfield")):
        if _collinear(pts):
            raise PointsError(
                f"{c.source}: all {n} points lie on one line {space}: add points off it "
                "(4 with no 3 on a line at the least)"
            )
        for k in range(n):
            rest = np.delete(pts, k, axis=0)
            if _collinear(rest):
                others = "all but " + c.names[k] if n > 4 else ", ".join(np.delete(c.names, k))
                raise PointsError(
                    f"{c.source}: {others} lie on one line {space}: a homography needs 4 "
                    "points with no 3 on a line; add points off it"
                )


def _inside(pts: np.ndarray, names: list[str], source: str, image_size, slack=0.0) -> None:
    w, h = image_size
    for p, name in zip(pts, names, strict=True):
        if not (-slack <= p[0] <= w + slack and -slack <= p[1] <= h + slack):
            raise PointsError(
                f"{source}: {name}: pixel [{p[0]:g}, {p[1]:g}] is outside the {w}x{h} image"
            )


def _collinear(pts: np.ndarray) -> bool:
    """Whether ``pts`` spread off their total-least-squares line by under ``COLLINEAR`` of
    their extent along it."""
    centred = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    along, off = centred @ vt[0], centred @ vt[1]
    extent = float(np.ptp(along))
    return extent == 0 or float(np.abs(off).max()) < COLLINEAR * extent


def fit_points(c: Correspondences, camera: CameraModel) -> PointsFit:
    """The mapping of checked pairs ``c`` through ``camera`` (the fiducials' fit); refuses a
    mirrored fit or one that misses the points by more than ``MAX_RMS_PER_DIAGONAL`` of the
    image diagonal."""
    check_points(c, camera.image_size)
    try:
        mapping = PlayfieldMapping.from_correspondences(camera, c.pixels, c.playfield)
    except MappingError as e:
        raise PointsError(f"{c.source}: {e}") from None
    mirrored = mapping.mirrored_at(c.playfield)
    if mirrored.any():
        name = c.names[int(np.argmax(mirrored))]
        raise PointsError(
            f"{c.source}: the fit sees the playfield mirrored (at {name}): x runs right and y "
            "up the playfield seen from above; check for swapped x/y or corners out of order "
            "(a mirrored video must be flipped first)"
        )
    err = mapping.pixel_residuals(c.pixels, c.playfield)
    rms_px = float(np.sqrt(np.mean(err**2)))
    limit = MAX_RMS_PER_DIAGONAL * math.hypot(*camera.image_size)
    if not rms_px <= limit:
        worst = int(np.nanargmax(err)) if np.isfinite(err).any() else 0
        raise PointsError(
            f"{c.source}: the fit misses the points by {rms_px:.1f} px RMS (> {limit:.1f}, 1% of "
            f"the image diagonal); {c.names[worst]} is worst ({err[worst]:.1f} px off): check "
            "its px and xy (or calibrate a strongly distorting lens: --camera-model)"
        )
    return PointsFit(mapping, rms_px, mapping.fit_rms_m, exact=len(c.pixels) == MIN_POINTS)
