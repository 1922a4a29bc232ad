"""The pure image steps of the ball and flipper tracker (thesis section 4.2.2, Figure 4.9).

Each step is a function of arrays: no state, no I/O, so each is tested alone. They work on
*crops*: a step takes the rectangle ``region`` = (x, y, width, height) it is applied to,
in OpenCV's Rect convention, and returns an image of that rectangle's size. The stateful
parts (the dynamic mask of step 4, the last ball position of step 9) live in
:mod:`pipeline.vision.tracker`.

Masks are uint8, 255 = foreground / allowed, 0 = background / masked, as OpenCV's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.vision import kernel

Region = tuple[int, int, int, int]  # (x, y, width, height), OpenCV's Rect convention


# --------------------------------------------------------------------------------------------
# Regions


def clip_region(region: Region | None, shape: tuple[int, ...]) -> Region:
    """``region`` clipped to an image of ``shape`` (H, W, ...); None is the whole image."""
    h, w = shape[0], shape[1]
    if region is None:
        return 0, 0, w, h
    x, y, rw, rh = region
    x, y, rw, rh = int(x), int(y), int(rw), int(rh)  # (no generator: called ~10 times a frame)
    x0, y0 = min(max(x, 0), w), min(max(y, 0), h)
    x1, y1 = min(max(x + rw, x0), w), min(max(y + rh, y0), h)
    return x0, y0, x1 - x0, y1 - y0


def crop(image: np.ndarray, region: Region) -> np.ndarray:
    """The view of ``image`` inside the (already clipped) ``region``."""
    x, y, w, h = region
    return image[y : y + h, x : x + w]


# --------------------------------------------------------------------------------------------
# Steps 1-5: foreground, threshold, fixed mask, dynamic mask, dilation then erosion


def subtract_background(model, image: np.ndarray, region: Region | None = None) -> np.ndarray:
    """Step 1: the model's foreground of ``image`` inside ``region`` (uint8 mask of its size).

    ``model`` is any background model with ``foreground(image, region)``: our GMM and
    averaging models, or the MOG2 peer wrapper.
    """
    return model.foreground(image, region)


def threshold(foreground: np.ndarray, level: int = 200, vote: int = 0) -> np.ndarray:
    """Step 2: black and white, white where ``foreground`` exceeds ``level`` and, with
    ``vote`` > 0, where at least ``vote`` of the 3x3 pixels around do too.

    Our models answer 0/255 and MOG2 marks shadows 127, which a level above 127 turns into
    background (a ball's shadow is not the ball). A 2.5-sigma test per channel calls ~4% of
    an empty table foreground, as isolated pixels; the neighbourhood vote removes them (the
    thesis tuned its threshold "to reduce noisy pixels") while a solid blob keeps its
    outline, so the dilation of step 5 does not glue noise onto the ball.
    """
    _, out = cv2.threshold(foreground, int(level), 255, cv2.THRESH_BINARY)
    if vote == 5:
        # The 3x3 majority of a 0/255 image is its 3x3 median, OpenCV's fastest filter.
        return cv2.medianBlur(out, 3)
    if vote > 0:
        # A 3x3 box mean of 0/255 is 255 * count / 9: keep pixels with count >= vote.
        mean = cv2.blur(out, (3, 3), borderType=cv2.BORDER_CONSTANT)
        _, out = cv2.threshold(mean, int(255 * (vote - 0.5) / 9), 255, cv2.THRESH_BINARY)
    return out


def apply_mask(binary: np.ndarray, allowed: np.ndarray, region: Region) -> np.ndarray:
    """Steps 3, 4 and 8: keep ``binary`` (a ``region`` crop) only where the full-frame mask
    ``allowed`` is 255. Works in place on ``binary`` and returns it."""
    return cv2.bitwise_and(binary, crop(allowed, region), dst=binary)


def fixed_mask(
    shape: tuple[int, int],
    playfield_polygon: np.ndarray,
    exclude: list[np.ndarray] = (),
) -> np.ndarray:
    """Step 3's mask: 255 inside the playfield outline (pixels, (N, 2)), 0 outside it and
    inside each ``exclude`` polygon (glare spots, the plunger lane's apron, ...)."""
    mask = np.zeros(shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(playfield_polygon).astype(np.int32)], 255)
    for poly in exclude:
        cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 0)
    return mask


def close_gaps(binary: np.ndarray, kernel: int) -> np.ndarray:
    """Step 5: dilation then erosion with the same ``kernel`` x ``kernel`` square.

    Joins the pieces of a ball that reflects the playfield (some of its pixels match the
    background) into one blob and fills its holes, without growing it.
    """
    if kernel <= 1:
        return binary
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel, kernel))
    # BORDER_CONSTANT 0 for both: a blob cut by the crop edge is not grown into the border.
    out = cv2.dilate(binary, k, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.erode(out, k, dst=out, borderType=cv2.BORDER_CONSTANT, borderValue=255)


# --------------------------------------------------------------------------------------------
# Step 6: contours


@dataclass(frozen=True)
class Blob:
    """One outer contour: area (px^2), bounding box and centroid, in full-frame pixels.

    ``size`` is the (width, height) of the box of the blob's equivalent ellipse (4 sigma of
    its second moments: 2r for a disc): unlike the bounding box, one stray noise pixel that
    the dilation joined to the outline hardly changes it.
    """

    area: float
    box: Region
    centroid: tuple[float, float]
    contour: np.ndarray  # (N, 1, 2) int32, full-frame pixels
    size: tuple[float, float] = (0.0, 0.0)


def find_blobs(
    binary: np.ndarray, region: Region, min_area: float = 0.0, stride: int = 1
) -> list[Blob]:
    """Step 6: the outer contours of ``binary`` (a ``region`` crop), by Suzuki's method
    (``cv2.findContours``), as full-frame blobs of at least ``min_area`` px^2.

    With ``stride`` s, ``binary`` holds every s-th pixel of the region (its pixel (i, j) is
    the frame's (x + i s, y + j s)): areas, boxes, centroids and outlines come back in
    full-frame pixels all the same."""
    s = stride
    # At stride 1 OpenCV adds the region's corner to the outlines itself.
    off = (region[0], region[1]) if s == 1 else (0, 0)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=off)
    x0, y0 = region[0] - off[0], region[1] - off[1]  # what the outlines still lack
    blobs = []
    for c in contours:
        m = cv2.moments(c)
        n = m["m00"]
        if n * s * s < max(min_area, 1e-9):
            continue
        size = (4.0 * s * math.sqrt(max(m["mu20"], 0.0) / n),
                4.0 * s * math.sqrt(max(m["mu02"], 0.0) / n))  # fmt: skip
        bx, by, bw, bh = cv2.boundingRect(c)
        centroid = (x0 + s * m["m10"] / n, y0 + s * m["m01"] / n)
        box = (x0 + s * bx, y0 + s * by, s * bw, s * bh)
        if s > 1:
            c = c * s + np.array([x0, y0], np.int32)
        blobs.append(Blob(n * s * s, box, centroid, c, size))
    return blobs


def sample(image: np.ndarray, region: Region | None, stride: int) -> np.ndarray:
    """Every ``stride``-th pixel of ``image`` inside ``region`` (None: all of it), from the
    region's corner on: ``image[y:y+h:s, x:x+w:s]`` as a contiguous array. Read by OpenCV's
    nearest-neighbour resize when the samples' grid fits in the image (exactly those pixels
    for a whole-number ratio, four times faster than numpy's strided copy of 3-byte pixels)."""
    x, y, w, h = clip_region(region, image.shape)
    gw, gh = -(-w // stride), -(-h // stride)
    if stride == 1 or gw == 0 or gh == 0:
        return np.ascontiguousarray(image[y : y + h, x : x + w])
    if y + gh * stride <= image.shape[0] and x + gw * stride <= image.shape[1]:
        block = image[y : y + gh * stride, x : x + gw * stride]
        return cv2.resize(block, (gw, gh), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(image[y : y + h : stride, x : x + w : stride])


def snap_region(region: Region, stride: int, shape: tuple[int, ...]) -> Region:
    """``region`` grown to start on the ``stride`` grid (x and y multiples of it), clipped to
    an image of ``shape``: the rectangle a strided step samples."""
    x, y, w, h = region
    sx, sy = (x // stride) * stride, (y // stride) * stride
    return clip_region((sx, sy, w + x - sx, h + y - sy), shape)


# --------------------------------------------------------------------------------------------
# Steps 7-8: flippers


@dataclass(frozen=True)
class FlipperShape:
    """What a raising bat looks like from the camera, for one flipper (pixels).

    The background is taken with the bats down, so a bat that leaves its rest uncovers the
    playfield beneath: ``zone`` (a mask of ``region``'s size) is the part of the resting
    bat that the bat has uncovered once it has turned ``trigger`` of its swing (the rest
    polygon less the bat at that angle). A blob there with about the zone's ``area`` and
    ``box`` (width, height) means the flipper is up; a ball rolling across the zone covers
    too little of it. Watching the uncovered rest rather than the raised bat makes "up" mean
    what the simulator's truth means (past ``trigger`` of the swing), so a bat half-way up is
    not called down. ``up_polygon`` and ``rest_polygon`` are masked while it is up.
    """

    side: str
    region: Region
    zone: np.ndarray  # uint8 (h, w) of region, 255 where the moving bat uncovers playfield
    area: float
    box: tuple[int, int]
    up_polygon: np.ndarray  # (N, 2) pixels
    rest_polygon: np.ndarray  # (N, 2) pixels
    sweep: tuple[np.ndarray, ...] = ()  # polygons covering the swing between them
    # Points on the bat's centre line at the middle angle of each sweep polygon (outside its
    # rest place), pixels (M, 2), and for each that polygon's index: where the bat is.
    probe: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.intp))
    probe_angle: np.ndarray = field(default_factory=lambda: np.empty(0, np.intp))
    probe_width: int = 1  # how many of those angles the bat spans


# Probe points this far (px) from a bat's rest place at least: its edge reads as foreground
# once the bat has left it (anti-aliasing, blur, the mask's own grow).
REST_CLEARANCE = 6.0


def flipper_shape(
    side: str,
    rest_polygon: np.ndarray,
    up_polygon: np.ndarray,
    trigger_polygon: np.ndarray,
    shape: tuple[int, int],
    sweep: tuple[np.ndarray, ...] = (),
    probe: tuple[np.ndarray, np.ndarray, int] | None = None,
) -> FlipperShape:
    """The :class:`FlipperShape` of a bat drawn as ``rest_polygon``, ``up_polygon`` and
    ``trigger_polygon`` (at the angle from which it counts as up), pixels (N, 2), in an
    image of ``shape`` (H, W); ``sweep``: polygons that cover the bat's swing between rest
    and up (masked with them: a bat seen half-way is masked too). ``probe``: points on the
    bat's centre line (M, 2), the index (M,) of the sweep polygon whose middle angle each
    is at, and how many angles the bat spans; those on or near the rest place (uncovered
    there whatever the angle) or off the image are dropped."""
    rest = np.asarray(rest_polygon, np.float64).reshape(-1, 2)
    up = np.asarray(up_polygon, np.float64).reshape(-1, 2)
    trigger = np.asarray(trigger_polygon, np.float64).reshape(-1, 2)
    sweep = tuple(np.asarray(p, np.float64).reshape(-1, 2) for p in sweep)
    pts = np.vstack([rest, up, *sweep])  # the whole swing: its probe points lie in it
    x0, y0 = np.floor(pts.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 3
    region = clip_region((x0, y0, x1 - x0, y1 - y0), shape)
    if region[2] == 0 or region[3] == 0:
        raise ValueError(f"{side} flipper lies outside the {shape[1]}x{shape[0]} image")
    off = np.array(region[:2], np.float64)
    zone = np.zeros((region[3], region[2]), np.uint8)
    cv2.fillPoly(zone, [np.round(rest - off).astype(np.int32)], 255)
    cv2.fillPoly(zone, [np.round(trigger - off).astype(np.int32)], 0)
    area = float(cv2.countNonZero(zone))
    if area == 0:
        raise ValueError(
            f"{side} flipper: the bat at its trigger angle covers all of its rest place "
            "(trigger too small for this image size)"
        )
    _, _, bw, bh = cv2.boundingRect(zone)
    probes = {}
    if probe is not None:
        pts, angle, width = probe
        pts = np.asarray(pts, np.float64).reshape(-1, 2)
        contour = rest.astype(np.float32).reshape(-1, 1, 2)
        rx, ry, rw, rh = region
        keep = np.array(
            [rx <= x < rx + rw - 0.5 and ry <= y < ry + rh - 0.5
             and cv2.pointPolygonTest(contour, (float(x), float(y)), True) < -REST_CLEARANCE
             for x, y in pts], bool,
        )  # fmt: skip
        probes = dict(
            probe=np.round(pts[keep]).astype(np.intp),
            probe_angle=np.asarray(angle, np.intp)[keep],
            probe_width=int(width),
        )
    return FlipperShape(side, region, zone, area, (bw, bh), up, rest, sweep, **probes)


# A bat's swing in SWEEP steps (the tip moves a few px from one to the next), probed at
# each step's middle angle at these fractions of its length from the pivot.
SWEEP, PROBE_ALONG = 32, (0.6, 0.8, 0.95)


def swinging_flipper(
    side: str,
    bat_at: Callable[[float], np.ndarray],
    centre_at: Callable[[float, np.ndarray], np.ndarray],
    rest: float,
    up: float,
    trigger: float,
    shape: tuple[int, int],
) -> FlipperShape:
    """The :class:`FlipperShape` of a bat that swings from angle ``rest`` to ``up`` (rad),
    counting as up past ``trigger`` of the way: ``bat_at(a)`` is its polygon at angle ``a``
    and ``centre_at(a, t)`` the points at fractions ``t`` of its length along its centre
    line, both in pixels; the sweep is the hulls of neighbouring poses, the probe the
    centre line at the middle angle of each."""
    poses = [bat_at(a) for a in np.linspace(rest, up, SWEEP + 1)]
    sweep = [cv2.convexHull(np.vstack(pair).astype(np.float32)).reshape(-1, 2)
             for pair in zip(poses[:-1], poses[1:], strict=True)]  # fmt: skip
    angles = rest + (np.arange(SWEEP) + 0.5) / SWEEP * (up - rest)
    t = np.asarray(PROBE_ALONG, np.float64)
    pts = np.vstack([centre_at(a, t) for a in angles])
    index = np.repeat(np.arange(SWEEP), t.size)
    # How many angles the bat spans: those at which it covers most points when half-way.
    bat = bat_at(angles[SWEEP // 2]).astype(np.float32).reshape(-1, 1, 2)
    inside = [cv2.pointPolygonTest(bat, (float(x), float(y)), False) >= 0 for x, y in pts]
    width = int(np.count_nonzero(2 * np.bincount(index, weights=inside) >= t.size))
    probe = (pts, index, max(width, 1))
    at_trigger = bat_at(rest + trigger * (up - rest))
    return flipper_shape(side, poses[0], poses[-1], at_trigger, shape, sweep, probe)


def flipper_zone_is_up(
    along: np.ndarray,
    shape: FlipperShape,
    area_range: tuple[float, float] = (0.5, 1.4),
    box_range: tuple[float, float] = (0.7, 1.3),
    trim: float = 0.02,
) -> bool:
    """Step 7: whether the foreground found in the flipper's zone shows its bat raised,
    given as the sorted coordinates ``along`` the zone's long side of its foreground pixels.

    It does when their count (the area of the blob they form) lies within ``area_range``
    times the zone's area and the span they cover within ``box_range`` times the zone's
    long side: the zone is a thin wedge along the bat, so a ball rolling over it covers a
    short piece, and a bat only starting to move uncovers too little. (The short side is a
    few pixels, which anti-aliasing alone changes.) The ``trim`` fraction of the pixels at
    each end is left out of the span: single noise pixels, which step 5 drops from a blob.
    Reading only the zone's pixels costs a few hundred pixels a frame instead of the box.
    """
    n = along.size
    if n < area_range[0] * shape.area or n > area_range[1] * shape.area:
        return False
    k = int(trim * n)
    span = float(along[n - 1 - k] - along[k] + 1)
    long_side = max(shape.box)
    return box_range[0] * long_side - 2 <= span <= box_range[1] * long_side + 2


def flipper_reach(on: np.ndarray, shape: FlipperShape) -> int:
    """How many of ``shape``'s sweep polygons (from rest) to mask for its bat now, given
    which of its ``probe`` points are foreground (``on``): all of them when no bat is seen.

    Along the swing only the bat itself reads as foreground (the playfield it has passed is
    background: the model knows the bat at rest only; its shadow is told apart), so the
    first run of foreground angles from rest is the bat's near edge, and the bat spans
    ``probe_width`` angles from there; a ball it is striking touches it beyond. Masking the
    swing only to the pose past the bat's middle keeps that ball in view (the whole swing
    hid most of it)."""
    n = len(shape.sweep)
    if n == 0 or shape.probe_angle.size == 0:
        return n
    points = np.bincount(shape.probe_angle, minlength=n)
    fg = np.bincount(shape.probe_angle, weights=np.asarray(on, bool), minlength=n)
    hit = (points > 0) & (2 * fg >= points)  # an angle is occupied when half its points are
    # The bat: the first run of occupied angles at least half its width (a stray pixel of
    # noise, or of the uncovered rest place, is no bat).
    need = max(1, (shape.probe_width + 1) // 2)
    runs = np.convolve(hit, np.ones(need, int), mode="valid") == need
    if not runs.any():
        return n
    middle = int(np.argmax(runs)) + (shape.probe_width - 1) // 2
    # Sweep polygon i spans poses i and i + 1, and probe angle i lies between them.
    return min(n, middle + 1)


def flipper_mask(
    shape: tuple[int, int],
    shapes: list[FlipperShape],
    up: dict[str, bool],
    grow: int = 2,
    reach: dict[str, int] | None = None,
) -> np.ndarray | None:
    """Step 8: the full-frame mask (255 allowed) that covers every raised bat, its rest
    place (uncovered playfield, foreground too), its swing between them (a bat on its way
    up or down, seen half-way in the frame a flip starts or ends) and ``grow`` px around
    them for blur; None when no flipper is up. ``reach`` (side: count, from
    :func:`flipper_reach`) masks only that many sweep polygons from rest, and the raised
    bat only when that is all of them."""
    raised = [s for s in shapes if up.get(s.side)]
    if not raised:
        return None
    mask = np.full(shape[:2], 255, np.uint8)
    for s in raised:
        r = len(s.sweep) if reach is None else reach.get(s.side, len(s.sweep))
        whole = r >= len(s.sweep)
        polys = (*((s.up_polygon,) if whole else ()), s.rest_polygon, *s.sweep[:r])
        for poly in polys:
            pts = np.round(poly).astype(np.int32)
            cv2.fillPoly(mask, [pts], 0)
            if grow > 0:
                cv2.polylines(mask, [pts], True, 0, thickness=2 * grow + 1)
    return mask


# --------------------------------------------------------------------------------------------
# Steps 9-10: search region, ball blob, centroid


def search_region(
    last_uv: tuple[float, float] | None,
    side: int,
    shape: tuple[int, ...],
    velocity_uv: tuple[float, float] | None = None,
) -> Region | None:
    """Step 9: a ``side`` x ``side`` square centred on where the ball should be now, clipped
    to the image (9a), or None, the whole image, when its position is unknown (9b).

    The centre is the last position, moved on by one frame of ``velocity_uv`` (px per frame)
    when that is known: a fast ball moves ~200 px a frame at 50 Hz, more than a square of a
    few ball diameters centred on the old position would hold.
    """
    if last_uv is None:
        return None
    u, v = last_uv
    if velocity_uv is not None:
        u, v = u + velocity_uv[0], v + velocity_uv[1]
    half = side // 2
    region = clip_region((int(round(u)) - half, int(round(v)) - half, side, side), shape)
    return region if region[2] > 0 and region[3] > 0 else None


def is_ball(
    blob: Blob,
    radius_px: float,
    area_range: tuple[float, float] = (0.4, 1.8),
    box_range: tuple[float, float] = (0.6, 1.6),
) -> bool:
    """Step 10's test: a blob of about a ball's area (``area_range`` times pi r^2) whose
    box is about a ball's diameter on both sides (``box_range`` times 2r).

    The box is the blob's moment box (:class:`Blob` ``size``), which a noise pixel stuck to
    the outline does not stretch as it does the bounding rectangle."""
    expected = math.pi * radius_px * radius_px
    if not area_range[0] * expected <= blob.area <= area_range[1] * expected:
        return False
    d = 2.0 * radius_px
    lo, hi = box_range[0] * d - 1, box_range[1] * d + 1
    return lo <= blob.size[0] <= hi and lo <= blob.size[1] <= hi


def pick_ball(
    blobs: list[Blob],
    radius_px: float,
    near: tuple[float, float] | None = None,
    area_range: tuple[float, float] = (0.4, 1.8),
    box_range: tuple[float, float] = (0.6, 1.6),
) -> Blob | None:
    """Step 10: the blob that is the ball: of those that pass :func:`is_ball`, the nearest
    to ``near`` (where the ball should be), else the one closest to a ball's area."""
    matches = [b for b in blobs if is_ball(b, radius_px, area_range, box_range)]
    if not matches:
        return None
    if near is not None:
        return min(matches, key=lambda b: math.dist(b.centroid, near))
    expected = math.pi * radius_px * radius_px
    return min(matches, key=lambda b: abs(b.area - expected))


def refine_centroid(
    binary: np.ndarray,
    region: Region,
    centre: tuple[float, float],
    radius: float,
    iterations: int = 4,
) -> tuple[float, float]:
    """Step 10's centroid made robust: the centroid of the foreground inside a disc of the
    ball's ``radius`` around the blob's centroid, re-centred ``iterations`` times (a mean
    shift). A shadow edge or a neighbouring object glued to the ball by step 5 pulls a
    plain blob centroid off by pixels; past one radius from the ball it no longer counts.
    ``binary`` is the ``region`` crop; coordinates are full-frame pixels."""
    x0, y0 = region[0], region[1]
    cu, cv = centre[0] - x0, centre[1] - y0
    reach = int(math.ceil(radius * 1.5)) + 1
    r0, c0 = max(int(cv) - reach, 0), max(int(cu) - reach, 0)
    window = binary[r0 : int(cv) + reach + 1, c0 : int(cu) + reach + 1]
    if kernel.COMPILED and window.size:
        box = (c0, r0, window.shape[1], window.shape[0])
        wu, wv = kernel.refine_centroid(binary, box, cu - c0, cv - r0, radius, iterations)
        return wu + c0 + x0, wv + r0 + y0
    pts = cv2.findNonZero(window)
    if pts is None:
        return centre
    # Relative to the start; one (N, 2) array, so each step is a few whole-array operations.
    rel = pts.reshape(-1, 2).astype(np.float64) + (c0 - cu, r0 - cv)
    du = dv = 0.0
    r2 = (radius * 1.05) ** 2
    for _ in range(iterations):
        q = rel - (du, dv)
        inside = np.einsum("ij,ij->i", q, q) <= r2
        n = int(np.count_nonzero(inside))
        if n == 0:
            break
        nu, nv = (inside.astype(np.float64) @ rel / n).tolist()
        done = abs(nu - du) + abs(nv - dv) < 0.01
        du, dv = nu, nv
        if done:
            break
    return cu + du + x0, cv + dv + y0


def fit_circle(
    points: np.ndarray,
    centre: tuple[float, float],
    radius: float,
    tol: float,
    radius_range: tuple[float, float] = (0.8, 1.25),
    iterations: int = 6,
    min_arc: float = 0.0,
) -> tuple[float, float] | None:
    """Step 10's centre from the ball's outline: the circle through the outline ``points``
    (N, 2, full-frame px) that lie within ``tol`` px of it, refitted ``iterations`` times
    from ``centre`` and ``radius`` (least squares, Kasa's linear fit). None when too few
    points fit (under ``min_arc`` of the circumference, the outline being one point per
    px) or the radius leaves ``radius_range`` times ``radius``.

    A chrome ball's rim mirrors the nearby playfield darkened, which the shadow test takes
    for the ball's shadow, and a shadow over a lamp can pass for the ball: both bend the
    blob's outline, in and out, along an arc. The silhouette is a circle (a capsule when
    blurred, which a circle fit centres all the same), so the outline points off the circle
    are dropped and the centre is the circle's, not the bent blob's."""
    fit = _fit_circle(points, centre, radius, tol, radius_range, iterations, min_arc)
    return None if fit is None else fit[:2]


def _fit_circle(points, centre, radius, tol, radius_range=(0.8, 1.25), iterations=6, min_arc=0.0):
    """:func:`fit_circle`'s fit as (u, v, outline points on the circle), or None."""
    fit = _refits(points, centre, radius, tol, iterations)
    if fit is None or not radius_range[0] * radius <= fit[2] <= radius_range[1] * radius:
        return None
    return None if fit[3] < min_arc * 2.0 * math.pi * radius else (fit[0], fit[1], fit[3])


def _refits(points, centre, radius, tol, iterations):
    """:func:`_fit_circle`'s refits, in the C kernel where it is built: (u, v, r, support)
    of the last, or None."""
    fit = kernel.fit_circle if kernel.COMPILED else _kasa_iterations
    return fit(points, centre, radius, tol, iterations)


def _kasa_iterations(points, centre, radius, tol, iterations):
    """:func:`_fit_circle`'s refits (numpy; the C kernel's twin): (u, v, r, support) of the
    last, or None when fewer than 8 points fit or the normal equations are singular."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(pts) < 8:
        return None
    # Relative to the start, which keeps the normal equations well conditioned. Kasa's fit
    # is linear in (2 ou, 2 ov, r^2 - ou^2 - ov^2): x^2 + y^2 = [x y 1] . sol.
    x, y = pts[:, 0] - centre[0], pts[:, 1] - centre[1]
    design = np.stack([x, y, np.ones_like(x)])  # (3, N)
    z = x * x + y * y
    ou = ov = 0.0
    r = radius
    keep = None
    for k in range(iterations):
        d = np.sqrt((x - ou) ** 2 + (y - ov) ** 2) - r
        # Wide first, to reach the circle from a start pixels off; then tight, so that the
        # ends of a bent stretch of the outline near the circle do not pull it.
        new = np.abs(d) <= (tol if k < 2 else max(0.5 * tol, 1.0))
        n = int(np.count_nonzero(new))
        if n < 8:
            return None
        if k > 2 and np.array_equal(new, keep):
            break
        keep = new
        sub = design[:, keep]
        try:  # the normal equations: 3x3, well conditioned around the start
            sol = np.linalg.solve(sub @ sub.T, sub @ z[keep])
        except np.linalg.LinAlgError:
            return None
        ou, ov = 0.5 * sol[0], 0.5 * sol[1]
        r = math.sqrt(max(sol[2] + ou * ou + ov * ov, 0.0))
    return centre[0] + ou, centre[1] + ov, r, int(np.count_nonzero(keep))


def ball_in_merged(
    binary: np.ndarray,
    region: Region,
    blobs: list[Blob],
    radius_px: float,
    near: tuple[float, float] | None,
    tol: float,
    min_arc: float = 0.45,
    core: tuple[float, float] = (0.7, 1.4),
    max_starts: int = 4,
) -> Blob | None:
    """Step 10 for a ball touching something (a raised bat, a bumper's skirt, a lit lamp's
    halo): one blob too big for :func:`is_ball` that holds a disc of about the ball's
    radius. Disc centres are where the blob's distance to its outside peaks locally (at
    least ``core[0]`` times the radius: a bat is narrower); from up to ``max_starts`` of
    them, nearest ``near`` first, a circle is fitted to the blob's outline
    (:func:`fit_circle`, over at least ``min_arc`` of the circumference), and the one the
    outline follows most is the ball. Of several blobs, the ball nearest ``near``. ``binary`` is the
    ``region`` crop after step 5."""
    expected = math.pi * radius_px * radius_px
    big = [b for b in blobs if b.area > 0.8 * expected]
    if not big:
        return None
    found = []
    for b in big:
        bx, by, bw, bh = b.box
        # The distance to the background (its holes too) in the blob's box alone, with a
        # border of background: the same distances as over the whole region (a search
        # square) inside the blob, whose outline bounds what is nearest.
        inside = np.zeros((bh + 2, bw + 2), np.uint8)
        cv2.drawContours(inside, [b.contour], -1, 255, -1, offset=(1 - bx, 1 - by))
        x, y = bx - region[0], by - region[1]
        held = inside[1:-1, 1:-1]
        cv2.bitwise_and(held, binary[y : y + bh, x : x + bw], dst=held)
        sub = cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_5)[1:-1, 1:-1]
        peak = float(sub.max())
        if peak < core[0] * radius_px or (near is None and peak > core[1] * radius_px):
            continue  # (near the expected place, a disc beside a bigger blob counts too)
        # Disc centres of at least core[0] r; tried nearest to where the ball should be
        # first (a few), the fit the outline follows most wins.
        starts = _disc_starts(sub, bx, by, core[0] * radius_px, near)
        uv = _best_circle(starts, lambda _, c=b.contour: c, radius_px, tol, min_arc, max_starts)
        if uv is None:
            continue
        found.append(Blob(expected, b.box, uv, b.contour, (2 * radius_px, 2 * radius_px)))
    if not found:
        return None
    if near is None:
        return found[0]
    return min(found, key=lambda b: math.dist(b.centroid, near))


def _disc_starts(
    dist: np.ndarray, x0: int, y0: int, depth: float, near: tuple[float, float] | None
) -> list[tuple[float, float]]:
    """Where discs may be centred: the local maxima of ``dist`` (a crop's distance to the
    background, its corner at full-frame (``x0``, ``y0``)) at least ``depth`` deep, in
    full-frame pixels, nearest ``near`` first (without it, deepest first)."""
    peaks = (dist >= depth) & (dist >= cv2.dilate(dist, np.ones((5, 5), np.uint8)))
    ys, xs = np.nonzero(peaks)
    us, vs = xs + x0, ys + y0
    key = -dist[ys, xs] if near is None else (us - near[0]) ** 2 + (vs - near[1]) ** 2
    return [(float(us[k]), float(vs[k])) for k in np.argsort(key, kind="stable")]


def _best_circle(starts, points_for, radius_px, tol, min_arc, max_starts):
    """Of the circles fitted (:func:`_fit_circle`) from up to ``max_starts`` of ``starts``
    (in their order; one within half a radius of a start tried is the same disc) to the
    outline points ``points_for(start)``, the centre (u, v) of the one they follow most,
    or None when none fits."""
    best, support = None, 0
    tried: list[tuple[float, float]] = []
    for start in starts:
        if any(math.dist(start, t) < 0.5 * radius_px for t in tried):
            continue  # the same disc
        tried.append(start)
        fit = _fit_circle(points_for(start), start, radius_px, tol, min_arc=min_arc)
        if fit is not None and fit[2] > support:
            best, support = fit[:2], fit[2]
        if len(tried) >= max_starts:
            break
    return best


def ball_in_ring(
    binary: np.ndarray,
    region: Region,
    radius_px: float,
    near: tuple[float, float],
    tol: float,
    min_arc: float = 0.35,
    core: float = 0.6,
    max_starts: int = 4,
) -> Blob | None:
    """Step 10 for a ball inside a ring of foreground that step 5 joined to it: its shadow
    over overlapping lamp halos, which the K = 2 model cannot call shadow (a halo has two
    states; where two overlap the table has four). Before step 5 the ball's outline is the
    edge of the thin gaps between it and the ring (the rim mirrors the table). ``binary``
    is the ``region`` crop before step 5.

    Disc centres are where the distance to the background peaks (at least ``core`` times
    the radius) within two radii of ``near``; from up to ``max_starts`` of them, nearest
    first, a circle is fitted to the edges around (outer and hole outlines alike) that have
    background just outside them, over at least ``min_arc`` of the circumference, and the
    one the edges follow most is the ball."""
    h, w = binary.shape
    padded = cv2.copyMakeBorder(binary, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_5)[1:-1, 1:-1]
    starts = [c for c in _disc_starts(dist, region[0], region[1], core * radius_px, near)
              if math.dist(c, near) <= 2 * radius_px]  # fmt: skip
    if not starts:
        return None
    contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE, offset=region[:2])
    edges = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)

    def disc_edges(start: tuple[float, float]) -> np.ndarray:
        # The disc's edges: about a radius away, with the gap (background) outside them,
        # not the ring's inner edges across the gap, which have the ring outside.
        rel = edges - start
        d = np.hypot(rel[:, 0], rel[:, 1])
        near_r = np.abs(d - radius_px) <= 0.5 * radius_px
        out = np.rint(edges[near_r] + rel[near_r] / d[near_r, None]).astype(np.int64)
        out -= region[:2]
        inside = (out[:, 0] >= 0) & (out[:, 0] < w) & (out[:, 1] >= 0) & (out[:, 1] < h)
        free = ~inside
        free[inside] = binary[out[inside, 1], out[inside, 0]] == 0
        return edges[near_r][free]

    best = _best_circle(starts, disc_edges, radius_px, tol, min_arc, max_starts)
    if best is None:
        return None
    # The ball as the disc fitted: its outline a polygon of that circle.
    centre = (int(round(best[0])), int(round(best[1])))
    r = int(round(radius_px))
    outline = cv2.ellipse2Poly(centre, (r, r), 0, 0, 360, 10).reshape(-1, 1, 2)
    box = (centre[0] - r, centre[1] - r, 2 * r + 1, 2 * r + 1)
    return Blob(math.pi * radius_px * radius_px, box, best, outline, (2 * radius_px, 2 * radius_px))


def box_distance(point: tuple[float, float], box: Region) -> float:
    """The distance from ``point`` to the nearest pixel of ``box`` (0 inside it)."""
    x, y, w, h = box
    du = max(x - point[0], 0.0, point[0] - (x + w))
    dv = max(y - point[1], 0.0, point[1] - (y + h))
    return math.hypot(du, dv)


def free_outline(blob: Blob, allowed: np.ndarray) -> np.ndarray:
    """``blob``'s outline points (M, 2) float64 that are not beside a pixel masked in
    ``allowed`` (full-frame, 0 where masked): where a mask cuts a blob, the cut is the
    mask's edge, not the ball's."""
    h, w = allowed.shape[:2]
    x, y, bw, bh = blob.box
    pts = blob.contour.reshape(-1, 2)
    x0, y0 = max(x - 1, 0), max(y - 1, 0)
    free = cv2.erode(allowed[y0 : min(y + bh + 1, h), x0 : min(x + bw + 1, w)], np.ones((3, 3)))
    return pts[free[pts[:, 1] - y0, pts[:, 0] - x0] > 0].astype(np.float64)


def ball_from_arc(
    blobs: list[Blob],
    radius_px: float,
    near: tuple[float, float],
    tol: float,
    allowed: np.ndarray,
    min_area: float = 0.15,
    min_arc: float = 0.25,
) -> Blob | None:
    """Step 10 for a ball partly masked (a raised bat's mask covers the playfield the bat
    uncovers, and the ball over it): of the blobs of at least ``min_area`` of a ball's area
    within a diameter of ``near``, the one whose outline away from the mask (``allowed``,
    full-frame, 0 where masked) is an arc of a circle of about the ball's radius, over at
    least ``min_arc`` of its circumference. The arc's circle (least squares from the arc's
    own points: a bounce puts the ball far from ``near``), refitted without its outliers,
    is the ball. None when no blob has one."""
    expected = math.pi * radius_px * radius_px
    best, support, uv = None, 0, None
    for b in blobs:
        if b.area < min_area * expected or box_distance(near, b.box) > 2 * radius_px:
            continue
        arc = free_outline(b, allowed)
        if len(arc) < max(8, min_arc * 2 * math.pi * radius_px):
            continue
        # Kasa's fit of the whole arc (one refit, every point in), then the robust refit
        # from its centre.
        whole = _refits(arc, tuple(arc.mean(axis=0)), radius_px, math.inf, 1)
        if whole is None:
            continue
        fit = _fit_circle(arc, whole[:2], radius_px, tol, min_arc=min_arc)
        if fit is not None and fit[2] > support:
            best, support, uv = b, fit[2], fit[:2]
    if best is None:
        return None
    return Blob(expected, best.box, uv, best.contour, (2 * radius_px, 2 * radius_px))


def centroid_to_playfield(uv: tuple[float, float], mapping) -> tuple[float, float] | None:
    """Step 10's last part: the centroid (distorted pixels) undistorted and mapped to the
    playfield frame (m) by ``mapping.to_playfield``; None without a mapping.

    Only this one point is undistorted, never the frame (thesis section 4.2).
    """
    if mapping is None:
        return None
    one = getattr(mapping, "point_to_playfield", None)
    if one is not None:
        return one(float(uv[0]), float(uv[1]))
    xy = np.asarray(mapping.to_playfield(np.asarray([uv], np.float64)), np.float64).reshape(-1)
    return float(xy[0]), float(xy[1])
