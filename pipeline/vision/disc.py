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


def _disc_kernel(radius: float) -> np.ndarray:
    n = int(math.ceil(radius))
    y, x = np.mgrid[-n : n + 1, -n : n + 1]
    k = (x * x + y * y <= radius * radius + 0.25).astype(np.float32)
    return k / k.sum()


def _ring_kernel(inner: float, outer: float) -> np.ndarray:
    n = int(math.ceil(outer))
    y, x = np.mgrid[-n : n + 1, -n : n + 1]
    d2 = x * x + y * y
    k = ((d2 > inner * inner) & (d2 <= outer * outer + 0.25)).astype(np.float32)
    return k / k.sum()


def disc_candidates(
    binary: np.ndarray, stride: int, radius_px: float, test: DiscTest, limit: int
) -> list[tuple[float, float]]:
    """Up to ``limit`` full-frame pixel points where ``binary`` (every ``stride``-th pixel
    of the frame, 255 foreground) holds a ball's disc: local maxima of disc support minus
    ring support, best first. The coarse test is looser than :func:`measure_disc`'s (the
    grid sees a disc of a few cells only)."""
    f = binary.astype(np.float32) * np.float32(1.0 / 255.0)
    r = max(radius_px / stride, 1.0)
    fill = cv2.filter2D(f, -1, _disc_kernel(r), borderType=cv2.BORDER_REPLICATE)
    ring = cv2.filter2D(f, -1, _ring_kernel(1.25 * r, 2.0 * r), borderType=cv2.BORDER_REPLICATE)
    score = fill - ring
    peak = cv2.dilate(score, np.ones((3, 3), np.uint8))
    ok = (score >= peak) & (fill >= 0.7 * test.fill) & (score > 0)
    ys, xs = np.nonzero(ok)
    if xs.size == 0:
        return []
    order = np.argsort(-score[ys, xs], kind="stable")[: 4 * limit]
    out: list[tuple[float, float]] = []
    for i in order:
        p = (float(xs[i] * stride), float(ys[i] * stride))
        if all(math.dist(p, q) > 2 * radius_px for q in out):  # one candidate per disc
            out.append(p)
        if len(out) == limit:
            break
    return out


def _support(binary: np.ndarray, region: Region, centre, inner: float, outer: float) -> float:
    """The fraction of ``binary``'s (a ``region`` crop) pixels from ``inner`` to ``outer``
    px of ``centre`` (full-frame) that are foreground; 1 where none lie in the crop."""
    h, w = binary.shape
    ys, xs = np.mgrid[0:h, 0:w]
    d2 = (xs + region[0] - centre[0]) ** 2 + (ys + region[1] - centre[1]) ** 2
    sel = (d2 >= inner * inner) & (d2 <= outer * outer)
    n = int(np.count_nonzero(sel))
    return float(np.count_nonzero(binary[sel])) / n if n else 1.0


def window_around(point, radius_px: float, test: DiscTest, shape) -> Region:
    """The full-resolution window :func:`measure_disc` reads around a candidate."""
    reach = int(math.ceil(max(2.2, test.streak_diameters) * radius_px)) + 2
    u, v = int(round(point[0])), int(round(point[1]))
    return steps.clip_region((u - reach, v - reach, 2 * reach + 1, 2 * reach + 1), shape)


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
