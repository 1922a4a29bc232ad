"""Step 9b's second look: the ball found by the support of its disc, not by its blob's shape.

A real chrome ball mirrors the playfield and the lamps around it, so against the background
only part of its disc is foreground (about half, in pieces: a crescent, a ring, sectors);
a compressed frame glues speckle to its outline; at a phone camera's exposure a moving ball
is a streak several radii long. Step 10's blob tests (area, box, roundness) reject all
three, though the ball is plainly there. What survives all three is support at the ball's
scale: a disc of the ball's radius around its centre is well covered by foreground, and the
ring just outside it is not (a lit flasher or a shaken print edge covers both; JPEG speckle
covers neither). A streak is a capsule as wide as the ball, whose centroid is the ball at
mid-exposure.

:func:`disc_candidates` scores the strided whole-frame foreground of step 9b with a disc
and a ring filter at the ball's scale; :func:`measure_disc` confirms one candidate at full
resolution and measures its centre. The tracker tries this only where its blob search
found nothing, so the thesis' path stays the fast one and the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.vision import steps
from pipeline.vision.steps import Blob, Region


@dataclass(frozen=True)
class DiscTest:
    """What counts as the ball's disc (``TrackerParams`` ``disc_*`` and ``streak_diameters``)."""

    fill: float  # at least this fraction of the disc of radius r is foreground
    ring: float  # at most this fraction of the ring from 1.25 r to 2 r is
    streak_diameters: float  # a streak up to this many ball diameters long is the ball
    # A blob inside step 10's area and box ranges (x the ball's) that step 10 refused for its
    # shape must at least have a round convex hull: a ball's pieces and glued speckle keep
    # the disc's outline (hull roundness 0.73-0.92 on JPEG and mirrored balls), a lit arrow
    # insert's hull is a triangle (~0.6).
    area_range: tuple[float, float] = (0.4, 1.8)
    box_range: tuple[float, float] = (0.6, 1.6)
    hull_roundness: float = 0.7


def _box_sums(f: np.ndarray, side: int) -> np.ndarray:
    """Per pixel, the sum of ``f`` over the ``side`` x ``side`` box centred there."""
    return cv2.boxFilter(f, -1, (side, side), normalize=False, borderType=cv2.BORDER_REPLICATE)


def _odd(x: float) -> int:
    return 2 * int(round((x - 1) / 2)) + 1


@dataclass(frozen=True)
class Candidate:
    """A place :func:`disc_candidates` found, and its coarse support there: a place rejected
    on one frame with about the same coarse support on the next (a lamp, a bumper cap: the
    table did not change there) need not be measured again (:meth:`unchanged`)."""

    point: tuple[float, float]  # full-frame px
    key: tuple[int, int, float, float]  # (grid x, grid y, disc fill, ring fill)

    def unchanged(self, other: Candidate) -> bool:
        """Whether ``other`` (a candidate of the frame before) is this place with about the
        same coarse support: within a grid cell, the disc's fill within 0.1 and the ring's
        within 0.05. A ball arriving there adds a disc's worth of foreground; sensor noise
        and a lamp's flicker move a cell or two of it."""
        x, y, f, r = self.key
        ox, oy, of, orr = other.key
        return abs(x - ox) <= 1 and abs(y - oy) <= 1 and abs(f - of) <= 0.1 and abs(r - orr) <= 0.05


def disc_candidates(
    binary: np.ndarray, stride: int, radius_px: float, test: DiscTest, limit: int
) -> list[Candidate]:
    """Up to ``limit`` full-frame pixel points where ``binary`` (every ``stride``-th pixel
    of the frame, 255 foreground) holds a ball's disc: local maxima of disc support minus
    ring support, best first. The coarse test is looser than :func:`measure_disc`'s (the
    grid sees a disc of a few cells only), and runs on squares of the disc's and the ring's
    areas (three box filters, O(1) a pixel: this runs on every frame the ball is lost,
    ~0.4 ms at 2048 x 1140 where round kernels took ~15)."""
    r = max(radius_px / stride, 1.0)
    disc_side = _odd(math.sqrt(math.pi) * r)  # a square of the disc's area
    if cv2.countNonZero(binary) < 0.7 * test.fill * disc_side * disc_side:
        return []  # too little foreground in the whole frame for any disc (an empty table)
    f = binary.astype(np.float32) * np.float32(1.0 / 255.0)
    inner, outer = _odd(math.sqrt(math.pi) * 1.25 * r), _odd(math.sqrt(math.pi) * 2.0 * r)
    if outer <= inner:
        outer = inner + 2
    disc_sum = _box_sums(f, disc_side)
    fill = disc_sum * np.float32(1.0 / disc_side**2)
    ring = (_box_sums(f, outer) - _box_sums(f, inner)) * np.float32(1.0 / (outer**2 - inner**2))
    score = fill - ring
    peak = cv2.dilate(score, np.ones((3, 3), np.uint8))
    ok = (score >= peak) & (fill >= 0.7 * test.fill) & (ring <= min(1.0, 1.5 * test.ring))
    ok &= score > 0
    ys, xs = np.nonzero(ok)
    if xs.size == 0:
        return []
    order = np.argsort(-score[ys, xs], kind="stable")[: 4 * limit]
    out: list[Candidate] = []
    for i in order:
        p = (float(xs[i] * stride), float(ys[i] * stride))
        if all(math.dist(p, c.point) > 2 * radius_px for c in out):  # one candidate per disc
            y, x = int(ys[i]), int(xs[i])
            out.append(Candidate(p, (x, y, float(fill[y, x]), float(ring[y, x]))))
        if len(out) == limit:
            break
    return out


def _support(binary: np.ndarray, region: Region, centre, inner: float, outer: float) -> float:
    """The fraction of ``binary``'s (a ``region`` crop) pixels from ``inner`` to ``outer``
    px of ``centre`` (full-frame) that are foreground; 1 where none lie in the crop."""
    h, w = binary.shape
    cu, cv = centre[0] - region[0], centre[1] - region[1]
    n = int(math.ceil(outer)) + 1
    c0, c1 = max(int(cu) - n, 0), min(int(cu) + n + 1, w)
    r0, r1 = max(int(cv) - n, 0), min(int(cv) + n + 1, h)
    if c1 <= c0 or r1 <= r0:
        return 1.0
    ys, xs = np.mgrid[r0:r1, c0:c1]
    d2 = (xs - cu) ** 2 + (ys - cv) ** 2
    sel = (d2 >= inner * inner) & (d2 <= outer * outer)
    n = int(np.count_nonzero(sel))
    return float(np.count_nonzero(binary[r0:r1, c0:c1][sel])) / n if n else 1.0


def window_around(point, radius_px: float, reach_r: float, shape) -> Region:
    """The full-resolution window :func:`measure_disc` reads around a candidate: ``reach_r``
    ball radii (and 2 px) each side of it, clipped to an image of ``shape``."""
    reach = int(math.ceil(reach_r * radius_px)) + 2
    u, v = int(round(point[0])), int(round(point[1]))
    return steps.clip_region((u - reach, v - reach, 2 * reach + 1, 2 * reach + 1), shape)


def touches_edge(binary: np.ndarray) -> bool:
    """Whether any foreground lies on the border of ``binary`` (a window: what is there
    may go on outside it, a streak longer than the window)."""
    return bool(binary[0].any() or binary[-1].any() or binary[:, 0].any() or binary[:, -1].any())


def measure_disc(
    binary: np.ndarray,
    region: Region,
    point,
    radius_px: float,
    test: DiscTest,
    tol: float,
    shape: tuple[int, int],
) -> Blob | None:
    """The ball near ``point`` in ``binary`` (step 5's closed full-resolution foreground of
    ``region``), or None: a capsule as wide as the ball and at most
    ``test.streak_diameters`` long (its centre the centroid: the ball at mid-exposure), else
    a disc of the ball's radius well covered with an empty ring around it whose outline
    follows the ball's circle (its centre the circle's, inside the frame of ``shape``,
    (height, width))."""
    r = radius_px
    blobs = [b for b in steps.find_blobs(binary, region) if _holds(b, point, r)]
    if not blobs:
        return None
    blob = min(blobs, key=lambda b: math.dist(b.centroid, point))
    if steps.is_ball(blob, r, test.area_range, test.box_range) and _hull_roundness(blob) < (
        test.hull_roundness
    ):
        return None
    # A capsule first: inside a streak the disc test passes anywhere along it, and the mean
    # shift stays where it started; the streak's centroid is the ball at mid-exposure.
    (_, _), (a, b), _ = cv2.minAreaRect(blob.contour.astype(np.float32))
    short, long = sorted((a, b))
    wide = 0.5 * 2 * r <= short <= 1.5 * 2 * r
    if wide and 1.6 * 2 * r < long <= test.streak_diameters * 2 * r:
        # A sharp capsule fills ~0.9 of its box; a faint streak, blended with the table it
        # crossed, only part of it: what a disc must hold, then.
        if blob.area >= test.fill * short * long:
            return Blob(blob.area, blob.box, blob.centroid, blob.contour, (long, short))
    centre = steps.refine_centroid(binary, region, point, r)
    fill = _support(binary, region, centre, 0.0, r)
    if fill < test.fill or _support(binary, region, centre, 1.25 * r, 2.0 * r) > test.ring:
        return None
    # The silhouette's edge is the ball's circle wherever the chrome differs from the table
    # (the outer arc of a crescent, the rim of a disc with speckle glued on): what a lit
    # insert's straight edges or a blob cut by the frame's edge do not have. The circle's
    # centre is the measure, and it must lie in the frame: a ball centred out is not seen.
    fitted = steps.fit_circle(blob.contour, centre, r, tol, min_arc=0.3)
    h, w = shape
    if fitted is None or math.dist(fitted, centre) > 0.5 * r:
        return None
    if not (0 <= fitted[0] <= w - 1 and 0 <= fitted[1] <= h - 1):
        return None
    return Blob(fill * math.pi * r * r, blob.box, fitted, blob.contour, (2 * r, 2 * r))


def _hull_roundness(blob: Blob) -> float:
    """4 pi A / P^2 of ``blob``'s convex hull (1 for a disc)."""
    hull = cv2.convexHull(blob.contour.astype(np.float32))
    perimeter = cv2.arcLength(hull, True)
    return 4 * math.pi * cv2.contourArea(hull) / perimeter**2 if perimeter > 0 else 0.0


def _holds(blob: Blob, point, r: float) -> bool:
    """Whether ``blob``'s outline comes within a ball radius of ``point``."""
    contour = blob.contour.astype(np.float32)
    return cv2.pointPolygonTest(contour, (float(point[0]), float(point[1])), True) >= -r
