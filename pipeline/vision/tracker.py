"""Ball and flipper tracker: the ten steps of thesis Figure 4.9 on crops of each frame.

Per frame (steps in :mod:`pipeline.vision.steps`):

1-7 in each flipper's zone (the rest place a raising bat uncovers), read pixel by pixel:
    background subtraction and threshold there; foreground of the zone's area and length
    means that flipper is up;
8   the raised bats, the playfield they uncovered and their swing between (a bat seen
    half-way up or down) are masked; where the ball may be near a raised bat, only as far
    along its swing as the bat is (its centre line read at 32 angles): a ball the bat is
    striking stays in view;
9   the ball is searched for in a square around where it should be (9a) or, when it is lost,
    in the whole frame (9b): a coarse pass over every ``acquire_stride``-th pixel finds the
    candidates, each is then confirmed by the search of 9a in a square around it;
1-6, 4 and 10 in the search square: the same steps with the dynamic mask too on every
    ``search_stride``-th pixel, then the ball blob by area and box; where it should be, the
    same steps at full resolution in a window around that blob, and its centre (the circle
    its outline follows: a chrome rim that mirrors the table reads as shadow and bites the
    blob) undistorted and mapped to the playfield. When the strided pass finds no ball, the
    square's part that holds foreground is searched at full resolution: a ball touching a
    bat, a bumper or a lamp's halo is then found by its disc in the merged blob, and one
    mostly under a raised bat's mask by the circle of its free arc, while it is tracked.

A new track (a whole-frame find, or the ball found again after a miss) must be round
(``min_roundness``; a lit arrow insert is not) and follow a circle. One that then neither
moves nor casts a shadow is a ball-like part of the table (a flashed lamp, seen while the
ball is in a ramp): it is masked until its entry expires. After a miss the whole-frame
search tries the candidates near where the ball was first, then the rest (a new ball
served across the table).

The dynamic mask (step 4) follows the thesis' rules: (a) blobs found beside the ball (not
the ball, not a flipper) are masked from the next frame on; (b) when the ball is not found
and a masked blob looks like the ball, that mask entry is removed (and the ball taken). An
entry also expires after ``mask_ttl_frames``, so that a mask made by a passing disturbance
(a bumper's skirt, a blink the model missed) does not stay for the whole game.

Only crops are touched on a tracked frame (a few hundred zone pixels, a sixteenth of the
square, one window), in C where the vision kernel is built (:mod:`pipeline.vision.kernel`):
~1 ms at 2048x1140 on one core here (``make bench``); a bad frame
yields ``found=False`` with the reason, never an exception.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.frame import Frame
from pipeline.vision import disc, steps
from pipeline.vision.background import FrameError, _check_frame
from pipeline.vision.steps import Blob, FlipperShape, Region

Range = tuple[float, float]
# A bat counts as up past this fraction of its swing: the simulator's truth
# (``FlipperBat.is_up``), so that detected and true states mean the same.
UP_FRACTION = 0.1
_MASKS_KEPT = 12  # step 8 masks cached (2.3 MB each at 2048x1140)


class TrackerParams(BaseModel):
    """Tuning of the tracker (the thesis tuned these by experiment; params.yaml ``tracker:``)."""

    model_config = ConfigDict(extra="forbid")

    threshold: int = Field(200, ge=0, le=254)  # step 2: above this is foreground
    vote: int = Field(5, ge=0, le=9)  # step 2: and this many of its 3x3 pixels too
    kernel: int = Field(5, ge=1, le=51)  # step 5: dilation/erosion square side, px
    min_blob_area: float = Field(12.0, ge=0)  # step 6: smaller blobs are noise, px^2
    flipper_area: Range = (0.5, 1.4)  # step 7: x the area the raised bat uncovers
    flipper_box: Range = (0.7, 1.3)  # step 7: x its long side (the span its pixels cover)
    flipper_grow: int = Field(3, ge=0)  # step 8: px masked around each bat for blur
    search_diameters: float = Field(3.5, gt=1)  # step 9a: square side in ball diameters
    search_speed_gain: float = Field(2.0, ge=0)  # and + this x the px moved per frame
    search_stride: int = Field(4, ge=1, le=8)  # step 9a: square searched at every n-th px,
    # the ball then measured (step 10) at full resolution in a window around its blob
    acquire_stride: int = Field(8, ge=1, le=16)  # step 9b: coarse pass over every n-th px
    # (at most: a ball of radius r is read at r / 2 at the finest)
    acquire_candidates: int = Field(4, ge=1)  # step 9b: candidates confirmed at full res
    reacquire_same_frame: bool = True  # a miss in the square searches the frame at once
    window_first: bool = True  # step 9a: a ball tracked last frame looked for first in a
    # window around where it should be; the square only when it is not there, whole, alone
    window_margin: float = Field(0.1, ge=0)  # the window: this x r beyond the ball's radius
    window_travel: float = Field(0.05, ge=0)  # and this x the px it moved last frame
    ball_area: Range = (0.55, 1.8)  # step 10: x pi r^2 (a lit lamp insert: ~0.45)
    ball_box: Range = (0.6, 1.6)  # step 10: x 2r, width and height
    mask_min_area: float = Field(40.0, ge=0)  # rule 4(a): blobs this big are masked, px^2
    mask_grow: int = Field(4, ge=0)  # rule 4(a): px added around a masked blob's box
    mask_clearance: float = Field(1.5, ge=0)  # rule 4(a): not within this x r of the ball
    mask_ttl_frames: int = Field(250, ge=1)  # a dynamic-mask entry lasts this many frames
    mask_max_balls: float = Field(4.0, gt=0)  # rule 4(a): blobs over this x a ball's area
    mask_max_per_frame: int = Field(3, ge=0)  # rule 4(a): more blobs than this: a shake
    max_coast_frames: int = Field(3, ge=0)  # frames the last position is kept when missed
    max_jump_diameters: float = Field(12.0, gt=0)  # while coasting: no farther candidates
    refine: bool = True  # step 10: centroid of the foreground within a ball radius
    circle_fit: bool = True  # step 10: then the centre of the circle the outline follows
    circle_tol: float = Field(0.1, gt=0)  # outline points within this x r of it count
    max_merged_frames: int = Field(10, ge=0)  # ball found merged with a blob: frames in a row
    min_roundness: float = Field(0.55, ge=0, le=1)  # a new track's blob: 4 pi A / P^2 (a
    # lit arrow insert ~0.45)
    static_frames: int = Field(3, ge=1)  # an acquired "ball" still this many frames: masked
    static_radius: float = Field(0.15, gt=0)  # still: within this x r of where it was found
    static_shadow: float = Field(0.1, ge=0, le=1)  # unless this much of the ring around is
    # shadow: a ball at rest (a ball-like lamp casts none)
    # Step 9b's second look (pipeline/vision/disc.py) where no blob passed step 10: a real
    # chrome ball reads as part of its disc, glued to JPEG speckle, or as a streak.
    disc_search: bool = True
    disc_fill: float = Field(0.35, gt=0, le=1)  # of the disc of radius r, foreground at least
    disc_ring: float = Field(0.3, ge=0, le=1)  # of the ring 1.25 r - 2 r, foreground at most
    disc_candidates: int = Field(6, ge=1)  # candidates confirmed at full resolution
    streak_diameters: float = Field(6.0, ge=1.6)  # a capsule up to this long is a moving ball
    disc_hull_roundness: float = Field(0.7, ge=0, le=1)  # a ball-sized blob step 10 found
    # not round: its convex hull at least this round (a lit arrow insert's ~0.6)


@dataclass
class Detection:
    """What the tracker found in one frame."""

    found: bool
    reason: str  # "ball" when found, else why not
    uv: tuple[float, float] | None = None  # centroid, distorted pixels
    xy: tuple[float, float] | None = None  # playfield frame, m (None without a mapping)
    flippers_up: dict[str, bool] = field(default_factory=dict)
    area: float = 0.0  # ball blob area, px^2
    region: Region | None = None  # the square searched last (None: the whole frame)


@dataclass
class TrackerGeometry:
    """Where things are in the image: what the tracker needs from the camera and table.

    ``fixed_mask`` (H, W) is 255 where the ball may be; ``flippers`` the raised-bat shapes;
    ``ball_radius_px`` the ball's radius in pixels.
    """

    shape: tuple[int, int]  # (H, W)
    ball_radius_px: float
    fixed_mask: np.ndarray
    flippers: list[FlipperShape]

    def __post_init__(self):
        self.shape = (int(self.shape[0]), int(self.shape[1]))
        if self.fixed_mask.shape != self.shape:
            raise ValueError(f"fixed_mask is {self.fixed_mask.shape}, expected {self.shape}")
        if not self.ball_radius_px > 1:
            raise ValueError(f"ball_radius_px = {self.ball_radius_px}: the ball must be > 2 px")


def flipper_polygon(spec, angle: float) -> np.ndarray:
    """The bat of ``spec`` (a playfield ``Flipper``) at ``angle`` rad, playfield frame (N, 2)."""
    from pipeline.sim.flipper import bat_polygon

    pts = np.asarray(bat_polygon(spec), np.float64)
    c, s = math.cos(angle), math.sin(angle)
    rot = pts @ np.array([[c, s], [-s, c]])
    return rot + np.asarray(spec.pivot, np.float64)


def geometry_from_playfield(
    playfield,
    mapping,
    shape: tuple[int, int],
    exclude: list[np.ndarray] = (),
    up_fraction: float = UP_FRACTION,
) -> TrackerGeometry:
    """The geometry of ``playfield`` seen through ``mapping`` (``to_pixels``/``to_playfield``)
    in an image of ``shape`` (H, W): the fixed mask (pixels on the table, less the
    ``exclude`` pixel polygons), both bats at rest, raised and at ``up_fraction`` of their
    swing (from where they count as up), and the ball's radius in pixels."""

    def px(xy) -> np.ndarray:
        return np.asarray(mapping.to_pixels(np.asarray(xy, np.float64)), np.float64).reshape(-1, 2)

    t = playfield.table
    polygon = getattr(mapping, "mask_polygon", None)
    if polygon is None:
        mask = table_mask(mapping, shape, (t.x_min, t.x_max, t.y_min, t.y_max))
    else:  # drawn by the user (`rig map --mask-polygon`): where the ball may be
        mask = polygon_mask(shape, polygon)
    for poly in exclude:
        cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 0)
    flippers = []
    for side, spec in playfield.flippers.items():
        pivot = np.asarray(spec.pivot, np.float64)

        def bat_at(a: float, spec=spec) -> np.ndarray:
            return px(flipper_polygon(spec, a))

        def centre_at(a: float, t: np.ndarray, spec=spec, pivot=pivot) -> np.ndarray:
            return px(pivot + np.outer(t * spec.length, (math.cos(a), math.sin(a))))

        rest_a, up_a = math.radians(spec.rest_deg), math.radians(spec.up_deg)
        flippers.append(
            steps.swinging_flipper(side, bat_at, centre_at, rest_a, up_a, up_fraction, shape)
        )
    # The radius where the ball usually is: the middle of the table (wide-angle lenses
    # shrink it towards the corners; step 10's ranges absorb that).
    cx, cy = 0.5 * (t.x_min + t.x_max), 0.5 * (t.y_min + t.y_max)
    r = playfield.ball.radius
    ring = px([(cx + r, cy), (cx - r, cy), (cx, cy + r), (cx, cy - r)])
    radius = 0.25 * (np.linalg.norm(ring[0] - ring[1]) + np.linalg.norm(ring[2] - ring[3]))
    return TrackerGeometry(shape, float(radius), mask, flippers)


def geometry_from_mask(
    shape: tuple[int, int], ball_radius_px: float, polygon: np.ndarray | None = None
) -> TrackerGeometry:
    """A generic geometry for a machine without a playfield YAML (``rig track-eval`` on a
    user's own frames): images of ``shape`` (H, W), a ball of ``ball_radius_px``, the fixed
    mask the whole frame or the pixel ``polygon`` (N, 2) of (u, v) points, and no flippers
    (their zones are then ordinary table: a raised bat is foreground the ball tests reject
    by shape)."""
    shape = (int(shape[0]), int(shape[1]))
    mask = np.full(shape, 255, np.uint8) if polygon is None else polygon_mask(shape, polygon)
    return TrackerGeometry(shape, float(ball_radius_px), mask, [])


def polygon_mask(shape: tuple[int, int], polygon) -> np.ndarray:
    """Step 3's fixed mask from a pixel ``polygon`` (N, 2) of (u, v) points: 255 inside."""
    pts = np.asarray(polygon, np.float64).reshape(-1, 2)
    if len(pts) < 3:
        raise ValueError(f"the mask polygon has {len(pts)} points: give at least 3")
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 255)
    return mask


def table_mask(
    mapping, shape: tuple[int, int], bounds: tuple[float, float, float, float], stride: int = 8
) -> np.ndarray:
    """Step 3's fixed mask from the table: 255 at the pixels whose playfield point lies inside
    ``bounds`` (x_min, x_max, y_min, y_max), m.

    Pixels are mapped to the playfield (not the outline to pixels): a wide-angle lens's
    distortion polynomial folds back outside the image, where projected outline points would
    land anywhere. Mapped on a ``stride`` grid and scaled up, which is exact to a few px.
    """
    h, w = shape
    us, vs = np.arange(0, w + stride, stride, float), np.arange(0, h + stride, stride, float)
    grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2)
    xy = np.asarray(mapping.to_playfield(grid), np.float64).reshape(len(vs), len(us), 2)
    x0, x1, y0, y1 = bounds
    inside = (xy[..., 0] > x0) & (xy[..., 0] < x1) & (xy[..., 1] > y0) & (xy[..., 1] < y1)
    inside &= np.isfinite(xy).all(axis=-1)
    coarse = np.where(inside, np.uint8(255), np.uint8(0))
    full = cv2.resize(coarse, (len(us) * stride, len(vs) * stride), interpolation=cv2.INTER_NEAREST)
    # Grid point k sits at pixel k*stride: shift by half a cell so each pixel takes its nearest.
    half = stride // 2
    full = np.pad(full, ((half, 0), (half, 0)), mode="edge")
    return np.ascontiguousarray(full[:h, :w])


class DynamicMask:
    """Step 4's mask: boxes of blobs seen beside the ball (rule 4(a)), removed when the ball
    turns up in one (rule 4(b)) or after ``ttl`` frames. ``allowed`` is 255 outside them."""

    def __init__(self, shape: tuple[int, int], ttl: int):
        self.shape = shape
        self.ttl = int(ttl)
        self.allowed = np.full(shape, 255, np.uint8)
        self.entries: list[tuple[Region, int]] = []  # (box, frame it was added)
        # Boxes of ball-like parts of the table (BallTracker._check_static): rule 4(b) does
        # not unmask them, only expiry does, or the whole-frame search would take them again.
        self.sticky: list[tuple[Region, int]] = []
        self.sticky_allowed = np.full(shape, 255, np.uint8)  # 255 outside the sticky boxes

    def __len__(self) -> int:
        return len(self.entries) + len(self.sticky)

    def _redraw(self) -> None:
        self.allowed.fill(255)
        self.sticky_allowed.fill(255)
        for (x, y, w, h), _ in self.entries + self.sticky:
            self.allowed[y : y + h, x : x + w] = 0
        for (x, y, w, h), _ in self.sticky:
            self.sticky_allowed[y : y + h, x : x + w] = 0

    def add(self, box: Region, frame: int, sticky: bool = False) -> None:
        """Rule 4(a): mask ``box`` (clipped to the image) from now on; a ``sticky`` box
        only expires."""
        box = steps.clip_region(box, self.shape)
        if box[2] and box[3]:
            (self.sticky if sticky else self.entries).append((box, frame))
            x, y, w, h = box
            self.allowed[y : y + h, x : x + w] = 0
            if sticky:
                self.sticky_allowed[y : y + h, x : x + w] = 0

    def remove_at(self, point: tuple[float, float]) -> int:
        """Rule 4(b): unmask every entry that holds ``point``; returns how many."""
        u, v = point
        keep = [
            e for e in self.entries if not (e[0][0] <= u < e[0][0] + e[0][2] and
                                            e[0][1] <= v < e[0][1] + e[0][3])
        ]  # fmt: skip
        removed = len(self.entries) - len(keep)
        if removed:
            self.entries = keep
            self._redraw()
        return removed

    def remove_overlapping(self, box: Region) -> int:
        """Rule 4(b) at the ball's edge: unmask every entry overlapping ``box``."""
        keep = [e for e in self.entries if not _overlaps(e[0], box)]
        removed = len(self.entries) - len(keep)
        if removed:
            self.entries = keep
            self._redraw()
        return removed

    def expire(self, frame: int) -> None:
        """Drop the entries older than ``ttl`` frames."""
        keep = [e for e in self.entries if frame - e[1] < self.ttl]
        sticky = [e for e in self.sticky if frame - e[1] < self.ttl]
        if len(keep) != len(self.entries) or len(sticky) != len(self.sticky):
            self.entries, self.sticky = keep, sticky
            self._redraw()

    def covers(self, region: Region) -> bool:
        """Whether any entry overlaps ``region``."""
        x, y, w, h = region
        return any(
            bx < x + w and x < bx + bw and by < y + h and y < by + bh
            for (bx, by, bw, bh), _ in self.entries + self.sticky
        )

    def clear(self) -> None:
        self.entries = []
        self.sticky = []
        self.allowed.fill(255)
        self.sticky_allowed.fill(255)


class _Coarse:
    """A background model tested on every ``stride``-th pixel (its ``coarse(stride)``), and
    the fixed mask read so: steps 9a's strided pass and 9b's whole-frame pass."""

    def __init__(self, model, fixed_mask: np.ndarray, stride: int):
        if not hasattr(model, "coarse"):
            raise TypeError(
                f"{type(model).__name__} has no coarse(stride): use GMMBackground, "
                "AveragingBackground, GainCompensated or a peer wrapper"
            )
        self.stride = stride
        self.model = model.coarse(stride)
        self.fixed = np.ascontiguousarray(fixed_mask[::stride, ::stride])

    def foreground(self, image: np.ndarray) -> np.ndarray:
        """The whole frame's strided foreground."""
        return self.model.foreground(steps.sample(image, None, self.stride))

    def region_foreground(self, image: np.ndarray, region: Region) -> np.ndarray | None:
        """``region``'s strided foreground (None where the model cannot read it so)."""
        return self.model.region_foreground(image, region)

    def binary(self, image, region: Region, level: int, vote: int, masks) -> np.ndarray | None:
        """Steps 1-3 (and the full-frame ``masks``) strided in one pass, where the model
        has one (the C kernel); else None."""
        fused = getattr(self.model, "binary", None)
        return None if fused is None else fused(image, region, level, vote, masks)

    def acquire(self, image: np.ndarray, level: int, vote: int, masks) -> np.ndarray | None:
        """Step 9b's whole strided frame through steps 1-3 (and the full-frame ``masks``) in
        one pass, where the model has one (the C kernel); else None."""
        fused = getattr(self.model, "acquire", None)
        return None if fused is None else fused(image, level, vote, masks)


class BallTracker:
    """The tracker of Figure 4.9 for one camera: ``track(frame) -> Detection``.

    ``model`` is the background (GMM, averaging, or the MOG2 peer), ``geometry`` where the
    table, bats and ball are in the image, ``mapping`` (optional) maps the ball's pixel
    centroid to the playfield frame: give the mapping onto the plane of the ball's centre
    (``PlayfieldMapping.at_height(ball radius)``), not the playfield's. With ``debug_dir``
    every frame is also written there annotated (the thesis' GUI mode), with its
    search-region mask. ``rim_bias`` (:class:`~pipeline.vision.rim_bias.RimBias`, optional)
    takes the chrome rim's outward offset off each reported centre.
    """

    def __init__(
        self,
        model,
        geometry: TrackerGeometry,
        params: TrackerParams | None = None,
        mapping=None,
        debug_dir: str | Path | None = None,
        rim_bias=None,
    ):
        self.model = model
        self.rim_bias = rim_bias
        self.geo = geometry
        self.p = params or TrackerParams()
        self.mapping = mapping
        self.shape = geometry.shape
        model_shape = getattr(model, "shape", None)
        if model_shape is not None and tuple(model_shape[:2]) != self.shape:
            raise ValueError(
                f"background model is {model_shape[1]}x{model_shape[0]} but the geometry is "
                f"{self.shape[1]}x{self.shape[0]}: build both for the same camera"
            )
        self.channels = int(model_shape[2]) if model_shape is not None else 3
        self.dynamic = DynamicMask(self.shape, self.p.mask_ttl_frames)
        # Steps 9b's and 9a's strided passes (one model copy when their strides agree). The
        # whole-frame pass needs a ball at least two cells in radius: a small image (a
        # low-resolution camera) reads it at a finer stride than ``acquire_stride``.
        s = self.acquire_stride = min(
            self.p.acquire_stride, max(1, int(geometry.ball_radius_px / 2))
        )
        g = self.p.search_stride
        self._coarse = _Coarse(model, geometry.fixed_mask, s)
        if g == 1:
            self._grid = None  # no strided pass: the square at full resolution
        else:
            self._grid = self._coarse if g == s else _Coarse(model, geometry.fixed_mask, g)
        # Step 8's masks by the raised bats and their reach: the bats held up (the whole
        # swing) kept; those of bats seen in mid-swing (a frame or two each) a few.
        self._flipper_masks: dict[tuple, np.ndarray | None] = {}
        # Steps 1-7 read only the pixels of each flipper's zone (a few hundred).
        self._zones = []
        for shape in geometry.flippers:
            ys, xs = np.nonzero(shape.zone)
            xs, ys = xs + shape.region[0], ys + shape.region[1]
            along = xs if shape.box[0] >= shape.box[1] else ys  # the zone's long side
            order = np.argsort(along, kind="stable")
            xs, ys, along = xs[order], ys[order], along[order]
            sampler = model.sampler(xs, ys) if hasattr(model, "sampler") else None
            self._zones.append((shape, xs, ys, along, sampler))
        self.reach: dict[str, int] = {}  # per raised bat, the sweep polygons it covers
        self._full_reach = {f.side: len(f.sweep) for f in geometry.flippers}
        # Step 8 reads each bat's probe points in their own box (a fifth of the bat's).
        self._probes = {}
        for f in geometry.flippers:
            if f.probe.size:
                box = cv2.boundingRect(f.probe.astype(np.int32).reshape(-1, 1, 2))
                self._probes[f.side] = (box, f.probe[:, 0] - box[0], f.probe[:, 1] - box[1])
        self._edge: np.ndarray | None = None  # see _frame_edge
        # Step 9b's second look: what counts as the ball's disc, from the params once.
        p = self.p
        self._disc_test = disc.DiscTest(p.disc_fill, p.disc_ring, p.streak_diameters,
                                        p.ball_area, p.ball_box, p.disc_hull_roundness)  # fmt: skip
        self.debug_dir = Path(debug_dir) if debug_dir is not None else None
        if self.debug_dir is not None:
            self.debug_dir.mkdir(parents=True, exist_ok=True)
        self.reset()

    # --- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the ball and the dynamic mask (a new game)."""
        self.frame_index = 0
        self.last_uv: tuple[float, float] | None = None
        self.velocity_uv: tuple[float, float] | None = None
        self.missed = 0
        self.merged_run = 0  # detections in a row found merged with another blob
        self.acquired: tuple[float, float] | None = None  # where an acquired track began
        self.still = 0  # frames since then that it has not moved
        self._merged = False
        self.dynamic.clear()
        # Step 9b's disc candidates the last frame rejected (disc.Candidate): the same place
        # with about the same coarse support is not measured again.
        self._disc_rejected: list = []

    @property
    def radius(self) -> float:
        return self.geo.ball_radius_px

    def _flipper_mask(self, up: dict[str, bool], reach: dict[str, int] | None = None):
        """Step 8's mask for the bats ``up`` reaching ``reach`` (default: their swings)."""
        full = self._full_reach
        reach = {**full, **(reach or {})}
        key = tuple(sorted((side, reach[side]) for side, u in up.items() if u))
        masks = self._flipper_masks
        if key not in masks:
            if len(masks) >= _MASKS_KEPT:  # drop the oldest mid-swing one
                old = next((k for k in masks if any(r < full[s] for s, r in k)), None)
                masks.pop(old if old is not None else next(iter(masks)))
            masks[key] = steps.flipper_mask(
                self.shape, self.geo.flippers, up, self.p.flipper_grow, reach
            )
        return masks[key]

    # --- the pipeline --------------------------------------------------------------------
    def _binary(self, image: np.ndarray, region: Region, fmask=None) -> np.ndarray:
        """Steps 1-3 (and 8, with the flipper mask ``fmask``) on ``region``: foreground,
        black and white, fixed mask; in one pass where the model has one (the C kernel)."""
        fused = getattr(self.model, "binary", None)
        if fused is not None:
            masks = [self.geo.fixed_mask] + ([] if fmask is None else [fmask])
            out = fused(image, region, self.p.threshold, self.p.vote, masks)
            if out is not None:
                return out
        fg = steps.subtract_background(self.model, image, region)
        out = steps.threshold(fg, self.p.threshold, self.p.vote)
        steps.apply_mask(out, self.geo.fixed_mask, region)
        return out if fmask is None else steps.apply_mask(out, fmask, region)

    def flippers(self, image: np.ndarray) -> dict[str, bool]:
        """Steps 1-7 in each flipper's zone: which flippers are up."""
        up = {}
        for shape, xs, ys, along, sampler in self._zones:
            # No shadow test: a raised bat uncovers its whole zone, which a passing ball's
            # shadow (a disc beside the ball) does not fill.
            if sampler is not None:
                fg = sampler.foreground(image)
            else:  # a model that answers crops only (MOG2's mask: shadows are 127)
                fg = steps.subtract_background(self.model, image, shape.region)
                fg = fg[ys - shape.region[1], xs - shape.region[0]]
            on = fg > self.p.threshold
            up[shape.side] = steps.flipper_zone_is_up(
                along[on], shape, self.p.flipper_area, self.p.flipper_box
            )
        return up

    def _reach(self, image: np.ndarray, up: dict[str, bool], region: Region | None):
        """Step 8's extent: how far along its swing each raised bat whose place ``region``
        (None: the whole frame) overlaps has come, read from the shadow-tested foreground at
        its probe points (a bat's own shadow beside it is no bat)."""
        self.reach = {}
        for shape in self.geo.flippers:
            if not up.get(shape.side) or shape.side not in self._probes:
                continue
            if region is not None and not _overlaps(region, shape.region):
                continue
            box, xs, ys = self._probes[shape.side]
            on = steps.subtract_background(self.model, image, box)[ys, xs] > self.p.threshold
            self.reach[shape.side] = steps.flipper_reach(on, shape)

    def _search(
        self,
        image: np.ndarray,
        region: Region,
        fmask,
        near,
        allow_merged: bool = False,
        new_track: bool = False,
    ) -> tuple[Blob | None, list[Blob], Region]:
        """Step 9a's search of ``region``; for a ball tracked in the last frame, first of a
        window around where it should be (:meth:`_search_window`). The square is searched
        at every ``search_stride``-th pixel first, and steps 1-6 and 10 at full resolution
        only in a window around the ball-like blob that pass finds where the ball should be
        (a sixteenth of the square's pixels at stride 4, plus the window). When the strided
        pass finds no ball there (hidden by the dynamic mask, touching another blob, too
        blurred), the full-resolution search of ``region`` decides.

        Returns (ball, the other blobs, the region searched: the window or ``region``)."""
        g = self.p.search_stride
        if self.p.window_first and near is not None and not new_track and not self.merged_run:
            # The ball tracked in the last frame: first a square about the ball's size around
            # where it should be (step 9(a) narrowed to the prediction). Found there whole,
            # the wider square is not searched; rule 4(a) masks what else the window holds.
            found = self._search_window(image, fmask, near, allow_merged)
            if found is not None:
                return found
        if g > 1:
            coarse, others, extent = self._search_strided(image, region, fmask, near, g)
            if coarse is not None and near is not None:
                # Only a ball where it should be (a diameter plus half a frame's travel):
                # a ball-like lamp the strided pass saw while the ball itself, blurred or
                # touching its shadow, did not pass there, is for the full search to reject.
                speed = math.hypot(*(self.velocity_uv or (0.0, 0.0)))
                if math.dist(coarse.centroid, near) > 2 * self.radius + 0.5 * speed:
                    coarse = None
            m = self.p.kernel + 2 * g
            if coarse is not None:
                # The blob reaches under a stride past its strided box, and step 5's closing
                # a kernel's half past that: a kernel and a stride of margin hold it all.
                x, y, w, h = coarse.box
                k = self.p.kernel + g
                window = steps.clip_region((x - k, y - k, w + 2 * k, h + 2 * k), self.shape)
                ball, near_others, _ = self._search_full(
                    image, window, fmask, coarse.centroid, allow_merged, new_track
                )
                if ball is not None:
                    others = [b for b in others if not _overlaps(b.box, window)] + near_others
                    return ball, others, region
            if extent is None:  # nothing in the square but the table: no ball to find
                return None, [], region
            # The full search, of the square's part that holds foreground (of any mask).
            x, y, w, h = extent
            window = _intersect((x - m, y - m, w + 2 * m, h + 2 * m), region)
            ball, others, _ = self._search_full(image, window, fmask, near, allow_merged, new_track)
            if ball is not None and _cut(ball.box, window, self.shape):
                # The ball at the square's edge, part of it outside (the square follows the
                # last velocity; a bounce leaves it): its centroid would be the part's.
                # Again around it, whole.
                side = 2 * (int(math.ceil(2 * self.radius)) + self.p.kernel) + 1
                whole = steps.search_region(ball.centroid, side, self.shape)
                again, near_others, _ = self._search_full(
                    image, whole, fmask, ball.centroid, allow_merged, new_track
                )
                if again is not None:
                    others = [b for b in others if not _overlaps(b.box, whole)] + near_others
                    ball = again
            return ball, others, region
        return self._search_full(image, region, fmask, near, allow_merged, new_track)

    def _search_window(self, image, fmask, near, allow_merged: bool):
        """Steps 1-6 and 10 in a window around ``near`` that holds the ball with a margin
        for the prediction's error (``window_margin`` radii and ``window_travel`` times the
        last frame's travel) and step 5's kernel: (ball, the other blobs, the window) when
        the ball is there, whole (its box not at the window's edge) and not merged with
        another blob; else None. About a sixth of the square's pixels, read once at full
        resolution, instead of the square's strided pass and the window around its blob."""
        p = self.p
        speed = math.hypot(*(self.velocity_uv or (0.0, 0.0)))
        reach = (1 + p.window_margin) * self.radius + p.window_travel * speed
        half = int(math.ceil(reach)) + p.kernel
        window = steps.search_region(near, 2 * half + 1, self.shape)
        if window is None or window[2] <= p.kernel or window[3] <= p.kernel:  # off the frame
            return None
        if self.dynamic.covers(window):
            # A masked box beside the ball (rule 4(a)): the square's search, which finds the
            # ball's own blob first and looks at full resolution only around it, keeps the box
            # off the ball's window where the predicted one would take it in.
            return None
        ball, others, _ = self._search_full(image, window, fmask, near, allow_merged)
        if ball is None or self._merged or _cut(ball.box, window, self.shape):
            self._merged = False
            return None
        return ball, others, window

    def _search_strided(self, image, region: Region, fmask, near, g: int):
        """Steps 1-6, 4, 8 and 10's blob test on every ``g``-th pixel of ``region``:
        (ball blob or None, other blobs, extent) in full-frame pixels; extent is the box of
        all foreground in the table's part of ``region`` (before the flipper and dynamic
        masks: what a full search there could find), None when there is none."""
        p = self.p
        region = steps.snap_region(region, g, self.shape)
        x, y, w, h = region
        dynamic = self.dynamic.allowed if self.dynamic.covers(region) else None
        binary = self._grid.binary(image, region, p.threshold, p.vote, [self.geo.fixed_mask])
        if binary is None:
            fg = self._grid.region_foreground(image, region)
            if fg is None:  # the shaken camera's pixels run off the frame: read in full
                fg = steps.sample(steps.subtract_background(self.model, image, region), None, g)
            binary = steps.threshold(fg, p.threshold, p.vote)
            grid = (x // g, y // g, binary.shape[1], binary.shape[0])
            cv2.bitwise_and(binary, steps.crop(self._grid.fixed, grid), dst=binary)
        bx, by, bw, bh = cv2.boundingRect(binary)
        extent = (x + g * bx, y + g * by, g * bw, g * bh) if bw else None
        for mask in (fmask, dynamic):
            if mask is not None:
                cv2.bitwise_and(binary, steps.sample(mask, region, g), dst=binary)
        binary = steps.close_gaps(binary, max(1, 2 * (p.kernel // (2 * g)) + 1))
        blobs = steps.find_blobs(binary, region, p.min_blob_area, stride=g)
        area, box = self._coarse_ranges(g, box_cells=0.5)
        ball = steps.pick_ball(blobs, self.radius, near, area, box)
        return ball, [b for b in blobs if b is not ball], extent

    def _coarse_ranges(self, stride: int, box_cells: float) -> tuple[Range, Range]:
        """Step 10's area and box ranges for blobs found at every ``stride``-th pixel, whose
        areas and boxes are quantised to the stride: widened by 1.5 cells per radius of area
        and ``box_cells`` cells of box."""
        p, k = self.p, stride / self.radius
        area = (p.ball_area[0] * (1 - 1.5 * k), p.ball_area[1] * (1 + 1.5 * k))
        return area, (p.ball_box[0] - box_cells * k, p.ball_box[1] + box_cells * k)

    def _search_full(
        self,
        image: np.ndarray,
        region: Region,
        fmask,
        near,
        allow_merged: bool = False,
        new_track: bool = False,
    ) -> tuple[Blob | None, list[Blob], Region]:
        """Steps 1-6, 4, 8 and 10 in ``region``; rule 4(b) when the ball is not there.
        With ``allow_merged`` (a ball tracked up to the last frame) also a ball that touches
        another blob (:func:`steps.ball_in_merged`): a bumper's cap is a disc too, so a
        lost ball is never looked for that way.

        Returns (ball, the other blobs, region)."""
        p = self.p
        binary = self._binary(image, region, fmask)
        masked = self.dynamic.covers(region)
        if masked and self.dynamic.sticky:
            steps.apply_mask(binary, self.dynamic.sticky_allowed, region)  # never unmasked
        before = binary.copy() if masked else None
        if masked:
            steps.apply_mask(binary, self.dynamic.allowed, region)
        unclosed = binary  # step 5 makes a new array: this one stays for the ball in a ring
        binary = steps.close_gaps(binary, p.kernel)
        blobs = steps.find_blobs(binary, region, p.min_blob_area)
        ball = steps.pick_ball(blobs, self.radius, near, p.ball_area, p.ball_box)
        tol = max(1.5, p.circle_tol * self.radius)
        ball_from_hidden = hidden_merged = False
        hidden = None
        if ball is None and before is not None:
            # Rule 4(b): look for the ball among what the dynamic mask hid.
            hidden = steps.close_gaps(before, p.kernel)
            candidates = steps.find_blobs(hidden, region, p.min_blob_area)
            ball = steps.pick_ball(candidates, self.radius, near, p.ball_area, p.ball_box)
            if ball is None and allow_merged and p.circle_fit:
                # The ball moved into a box masked beside it last frame (a lit halo it
                # touched), and touches that halo still: its disc in what the box hid.
                ball = steps.ball_in_merged(hidden, region, candidates, self.radius, near, tol)
                hidden_merged = ball is not None
            if ball is not None:
                self.dynamic.remove_at(ball.centroid)
                blobs = candidates
                ball_from_hidden = True
        if ball is not None and before is not None and not ball_from_hidden:
            # Rule 4(b) for a ball found at the edge of a masked box: the box is stale (the
            # ball is there now) and hides part of it, which would pull its centroid.
            x, y, w, h = ball.box
            g = int(math.ceil(0.5 * self.radius))
            if self.dynamic.remove_overlapping((x - g, y - g, w + 2 * g, h + 2 * g)):
                binary = steps.apply_mask(before, self.dynamic.allowed, region)
                binary = steps.close_gaps(binary, p.kernel)
                blobs = steps.find_blobs(binary, region, p.min_blob_area)
                ball = steps.pick_ball(blobs, self.radius, near, p.ball_area, p.ball_box)
        fitted = None
        if ball is not None and p.refine and not hidden_merged:  # a disc's centre already
            grid = hidden if ball_from_hidden else binary
            uv = steps.refine_centroid(grid, region, ball.centroid, self.radius)
            if p.circle_fit:
                # Beside a raised bat, only the outline off its mask is the ball's.
                outline = ball.contour if fmask is None else steps.free_outline(ball, fmask)
                fitted = steps.fit_circle(outline, uv, self.radius, tol, min_arc=0.3)
            ball = dataclasses.replace(ball, centroid=fitted or uv)
        self._merged = hidden_merged
        if allow_merged and p.circle_fit and not hidden_merged and (ball is None or fitted is None):
            # The ball touching a bat, a bumper or a lit halo: in one blob too big for a
            # ball, or cut by the raised bat's mask (a ball rolling over the bat's rest
            # place): look for its disc in the blobs, then without the flipper mask.
            merged = steps.ball_in_merged(binary, region, blobs, self.radius, near, tol)
            if merged is None and fmask is not None and steps.crop(fmask, region).min() == 0:
                raw = self._binary(image, region)
                if masked:
                    steps.apply_mask(raw, self.dynamic.allowed, region)
                raw = steps.close_gaps(raw, p.kernel)
                merged = steps.ball_in_merged(
                    raw, region, steps.find_blobs(raw, region, p.min_blob_area), self.radius,
                    near, tol,
                )  # fmt: skip
                if merged is None and near is not None:
                    # The ball over the raised bat's rest place, half of it masked: the
                    # part left still has the ball's outline along its free side.
                    merged = steps.ball_from_arc(blobs, self.radius, near, tol, fmask)
            if merged is None and near is not None:
                # The ball's shadow ringed it with foreground (over overlapping halos):
                # its outline is the edge of the gaps step 5 closed.
                merged = steps.ball_in_ring(unclosed, region, self.radius, near, tol)
            if merged is not None:
                blobs = [b for b in blobs if not _overlaps(b.box, merged.box)]
                ball = merged
                self._merged = True
        if ball is None and near is not None and p.circle_fit and _at_edge(region, self.shape):
            # The ball part out of the frame (the table may run to the image's edge): the
            # part in it has the ball's outline along its inner side. Its centre must be in
            # the frame, as the truth's "visible" asks (off it the Kalman filter predicts).
            edge = self._frame_edge()
            ball = steps.ball_from_arc(
                blobs, self.radius, near, tol, edge if fmask is None else cv2.min(fmask, edge)
            )
            if ball is not None and not _inside(ball.centroid, self.shape):
                ball = None
            self._merged = ball is not None
        if new_track and ball is not None and not self._merged and not self._round(ball, fitted):
            ball = None  # an insert's arrow or triangle, lit, about a ball's size
        others = [b for b in blobs if b is not ball]
        return ball, others, region

    def _frame_edge(self) -> np.ndarray:
        """A full-frame mask with the frame's outermost pixels masked (made once): where a
        blob meets the image's edge, the cut is the edge's, not the ball's outline."""
        if self._edge is None:
            self._edge = np.full(self.shape, 255, np.uint8)
            self._edge[[0, -1], :] = 0
            self._edge[:, [0, -1]] = 0
        return self._edge

    def _round(self, ball: Blob, fitted) -> bool:
        """Whether a new track's ``ball`` looks round: its outline follows a circle (where
        fitted) and its roundness 4 pi area / perimeter^2 is at least ``min_roundness``
        (a disc ~0.85 on the pixel grid, a ball blurred to twice its length ~0.8)."""
        p = self.p
        if p.refine and p.circle_fit and fitted is None:
            return False
        perimeter = cv2.arcLength(ball.contour, True)
        return perimeter > 0 and 4 * math.pi * ball.area / perimeter**2 >= p.min_roundness

    def _square(self, speed: float = 0.0) -> int:
        """Step 9a's square side, px: a few ball diameters plus the distance it travels."""
        d = 2.0 * self.radius
        return int(math.ceil(self.p.search_diameters * d + self.p.search_speed_gain * speed))

    def _acquire(
        self, image: np.ndarray, fmask, near=None
    ) -> tuple[Blob | None, list[Blob], Region | None]:
        """Step 9b: the whole frame, coarse first, each candidate confirmed at full res.

        Candidates are tried nearest first to ``near`` (where a ball just lost should be),
        else closest to a ball's area first: a lamp or a bumper cap of about a ball's size
        elsewhere on the table must not win over the ball that left the search square."""
        p, s = self.p, self.acquire_stride
        masks = [self.geo.fixed_mask] + ([] if fmask is None else [fmask])
        binary = self._coarse.acquire(image, p.threshold, p.vote, masks)
        if binary is None:
            fg = self._coarse.foreground(image)
            binary = steps.threshold(fg, p.threshold, p.vote)
            cv2.bitwise_and(binary, self._coarse.fixed, dst=binary)
            if fmask is not None:
                cv2.bitwise_and(binary, steps.sample(fmask, None, s), dst=binary)
        # The dynamic mask is not applied here: every ball-like blob is confirmed below, where
        # rules 4(a)/(b) apply; a coarse pass that skipped masked blobs would lose rule 4(b).
        raw = binary
        binary = steps.close_gaps(binary, max(1, round(p.kernel / s)))
        whole = (0, 0, image.shape[1], image.shape[0])
        blobs = steps.find_blobs(binary, whole, p.min_blob_area, stride=s)
        area, box = self._coarse_ranges(s, box_cells=1.0)
        cands = [b for b in blobs if steps.is_ball(b, self.radius, area, box)]
        expected = math.pi * self.radius**2
        by_area = lambda b: abs(b.area - expected)  # noqa: E731
        if near is not None:
            reach = p.max_jump_diameters * 2.0 * self.radius
            dist = lambda b: math.dist(b.centroid, near)  # noqa: E731
            close = sorted((b for b in cands if dist(b) <= reach), key=dist)
            # Then the rest, as without a last position: a new ball served far from where
            # the last one drained (new tracks are checked for roundness and stillness).
            cands = close + sorted((b for b in cands if dist(b) > reach), key=by_area)
        else:
            cands.sort(key=by_area)
        side = self._square()
        last = None
        m = p.kernel + 2 * s
        for b in cands[: p.acquire_candidates]:
            region = steps.search_region(b.centroid, side, self.shape)
            last = region
            # Straight to full resolution around the coarse blob (the coarse pass was this
            # candidate's strided pass); the square's search where that finds no ball.
            x, y, w, h = b.box
            window = steps.clip_region((x - m, y - m, w + 2 * m, h + 2 * m), self.shape)
            ball, others, _ = self._search_full(image, window, fmask, b.centroid, new_track=True)
            if ball is not None:
                # The other blobs of the square, as the coarse pass saw them (rule 4(a)).
                others += [c for c in blobs if c is not b and _overlaps(c.box, region)
                           and not _overlaps(c.box, window)]  # fmt: skip
                return ball, others, region
            ball, others, region = self._search(image, region, fmask, b.centroid, new_track=True)
            if ball is not None:
                return ball, others, region
        if fmask is not None:
            found = self._acquire_beside_bat(image, fmask, blobs, side)
            if found[0] is not None:
                return found
        if p.disc_search:
            ball = self._acquire_disc(image, fmask, raw, near)
            if ball is not None:
                region = steps.search_region(ball.centroid, side, self.shape)
                others = [b for b in blobs if _overlaps(b.box, region)
                          and not _overlaps(b.box, ball.box)]  # fmt: skip
                return ball, others, region
        return None, [], last

    def _acquire_disc(self, image, fmask, coarse, near) -> Blob | None:
        """Step 9b's second look (:mod:`pipeline.vision.disc`): the ball by its disc's
        support on the strided foreground ``coarse``, confirmed at full resolution; the
        candidates near where the ball should be first. Masked boxes stay masked."""
        p, test = self.p, self._disc_test
        candidates = disc.disc_candidates(
            coarse, self.acquire_stride, self.radius, test, p.disc_candidates
        )
        if near is not None:
            candidates.sort(key=lambda c: math.dist(c.point, near))
        tol = max(1.5, p.circle_tol * self.radius)
        seen, self._disc_rejected = self._disc_rejected, []
        for c in candidates:
            self._disc_rejected.append(c)
            if any(c.unchanged(old) for old in seen):
                continue
            point = c.point
            # A disc's window first (most candidates are rejected there, at a tenth of the
            # pixels); a streak's where foreground runs on past its edge.
            for reach in (2.2, max(2.2, p.streak_diameters)):
                window = disc.window_around(point, self.radius, reach, self.shape)
                binary = self._binary(image, window, fmask)
                if self.dynamic.covers(window):
                    steps.apply_mask(binary, self.dynamic.allowed, window)
                binary = steps.close_gaps(binary, p.kernel)
                if reach < p.streak_diameters and disc.touches_edge(binary):
                    continue
                ball = disc.measure_disc(binary, window, point, self.radius, test, tol, self.shape)
                if ball is not None:
                    self._disc_rejected.pop()
                    return ball
                break
        return None

    def _acquire_beside_bat(self, image, fmask, blobs, side: int):
        """A new ball that touches a raised bat (a cradled ball at rest, the bat still up or
        on its way down): one blob with the bat's part its mask leaves, too big for a ball,
        so only its disc (:func:`steps.ball_in_merged`) finds it. Looked for in the blobs
        over a bat's place only: elsewhere a disc in a merged blob may be a bumper's cap."""
        zones = [s.region for s in self.geo.flippers]
        m = self.p.kernel + 2 * self.acquire_stride
        for b in blobs:
            if not any(_overlaps(b.box, z) for z in zones):
                continue
            x, y, w, h = b.box
            window = steps.clip_region((x - m, y - m, w + 2 * m, h + 2 * m), self.shape)
            ball, others, _ = self._search_full(
                image, window, fmask, b.centroid, allow_merged=True, new_track=True
            )
            if ball is not None:
                return ball, others, steps.search_region(ball.centroid, side, self.shape)
        return None, [], None

    def _mask_others(self, others: list[Blob], ball: Blob | None) -> None:
        """Rule 4(a): blobs beside the ball (not near it, not on a flipper) are masked."""
        if ball is None:
            return
        p = self.p
        clear = p.mask_clearance * self.radius
        bu, bv = ball.centroid
        big = p.mask_max_balls * math.pi * self.radius**2
        candidates = [b for b in others if p.mask_min_area <= b.area <= big]
        if len(candidates) > p.mask_max_per_frame:
            # Many blobs at once is the camera shaking (every edge of the print moves), not
            # objects: masking them would blind the tracker for mask_ttl_frames.
            return
        for b in candidates:
            # Distance from the ball's centre to the blob's box: its shadow and pieces of it
            # move with it and must not be masked.
            if steps.box_distance((bu, bv), b.box) < self.radius + clear:
                continue
            x, y, w, h = b.box
            if any(_overlaps(b.box, f.region) for f in self.geo.flippers):
                continue
            g = p.mask_grow
            self.dynamic.add((x - g, y - g, w + 2 * g, h + 2 * g), self.frame_index)

    def track(self, frame) -> Detection:
        """Find the ball and the flipper states in ``frame`` (a :class:`Frame` or an image).

        Never raises on a bad image: ``found`` is False and ``reason`` says what was wrong.
        """
        image = frame.image if isinstance(frame, Frame) else frame
        try:
            image = _check_frame(image, (*self.shape, self.channels))
        except FrameError as e:
            self.frame_index += 1
            self._lose()
            return Detection(False, f"bad frame: {e}")
        prepare = getattr(self.model, "prepare_frame", None)
        if prepare is not None:  # a rolling shutter's flicker bands out (illumination.py)
            image = prepare(image)
        begin = getattr(self.model, "begin_frame", None)
        if begin is not None:
            begin(image)
        self.dynamic.expire(self.frame_index)
        up = self.flippers(image)
        ball = None
        others: list[Blob] = []
        region = None
        near = None
        self._merged = False
        if self.last_uv is not None:
            vel = self.velocity_uv or (0.0, 0.0)
            near = (self.last_uv[0] + vel[0], self.last_uv[1] + vel[1])
            side = self._square(math.hypot(*vel))
            region = steps.search_region(self.last_uv, side, self.shape, vel)
        self._reach(image, up, region)
        fmask = self._flipper_mask(up, self.reach)
        if region is not None:  # (a region only where the ball was)
            allow = self.missed == 0 and self.merged_run < self.p.max_merged_frames
            # After a miss, as in the whole-frame search: only a blob with a round outline.
            ball, others, region = self._search(
                image, region, fmask, near, allow, new_track=self.missed > 0
            )
        merged = self._merged and ball is not None
        if ball is None and (self.last_uv is None or self.p.reacquire_same_frame):
            ball, others, acq_region = self._acquire(image, fmask, near)
            merged = False
            region = acq_region if ball is not None else None
            if ball is not None:
                self.acquired, self.still = ball.centroid, 0
        elif ball is not None and self.missed > 0 and self.acquired is None:
            # Found again after a miss, where the ball was predicted: perhaps not the ball
            # (a ball-like lamp near the path of a ball too fast or blurred to see), so
            # checked as a whole-frame find is.
            self.acquired, self.still = ball.centroid, 0
        elif ball is not None and self.acquired is not None:
            ball = self._check_static(image, ball)
        self._mask_others(others, ball)
        self.merged_run = self.merged_run + 1 if merged else 0
        det = self._result(ball, up, region)
        if self.debug_dir is not None:
            from pipeline.vision.debug import write_debug_frame

            write_debug_frame(self.debug_dir, self.frame_index, image, self, det, others)
        self.frame_index += 1
        return det

    def _check_static(self, image: np.ndarray, ball: Blob) -> Blob | None:
        """A track found by the whole-frame search that has not moved for ``static_frames``
        frames and casts no shadow is a ball-like part of the table (a flashed lamp insert, a
        bumper's cap seen while the ball is in a ramp), not the ball: its box is masked until
        the entry expires (rule 4(b) does not unmask it) and the track dropped. A track that
        moves, or that darkens the table around it as the ball does (a ball served onto a
        ramp, waiting there), is the ball: it is not checked again until the next
        whole-frame search."""
        if math.dist(ball.centroid, self.acquired) >= self.p.static_radius * self.radius:
            self.acquired = None
            return ball
        self.still += 1
        if self.still < self.p.static_frames:
            return ball
        if self._shadow_fraction(image, ball.centroid) >= self.p.static_shadow:
            self.acquired = None
            return ball
        x, y, w, h = ball.box
        g = self.p.mask_grow
        self.dynamic.add((x - g, y - g, w + 2 * g, h + 2 * g), self.frame_index, sticky=True)
        self.acquired = None
        self.last_uv = self.velocity_uv = None
        self.missed = self.p.max_coast_frames
        return None

    def _shadow_fraction(self, image: np.ndarray, centre: tuple[float, float]) -> float:
        """The fraction of the ring from 1 to 1.6 ball radii around ``centre`` that the
        background labels shadow (127; 0 for a model that labels none)."""
        r = self.radius
        reach = int(math.ceil(1.6 * r))
        u, v = int(round(centre[0])), int(round(centre[1]))
        region = steps.clip_region((u - reach, v - reach, 2 * reach + 1, 2 * reach + 1), self.shape)
        fg = steps.subtract_background(self.model, image, region)
        ys, xs = np.mgrid[region[1] : region[1] + region[3], region[0] : region[0] + region[2]]
        d2 = (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2
        ring = (d2 >= r * r) & (d2 <= (1.6 * r) ** 2)
        n = int(np.count_nonzero(ring))
        return float(np.count_nonzero(fg[ring] == 127)) / n if n else 0.0

    def _lose(self) -> None:
        self.missed += 1
        if self.missed > self.p.max_coast_frames:
            self.last_uv = self.velocity_uv = None

    def _result(self, ball: Blob | None, up: dict[str, bool], region) -> Detection:
        if ball is None:
            self._lose()
            why = "no ball-like blob in the search region or the frame"
            return Detection(False, why, flippers_up=up, region=region)
        uv = ball.centroid  # in the background's pixels (the shake taken out)
        if self.last_uv is not None:
            n = self.missed + 1  # frames since the last detection
            self.velocity_uv = ((uv[0] - self.last_uv[0]) / n, (uv[1] - self.last_uv[1]) / n)
        else:
            self.velocity_uv = None
        self.last_uv = uv
        self.missed = 0
        if self.rim_bias is not None:
            # The blob's centre lies outward of the ball's (its rim mirrors the floor):
            # reported corrected; searched for where the blob will be (last_uv stays).
            uv = self.rim_bias.correct(uv)
        # The playfield point from the still image's pixel; the reported pixel is where the
        # ball is in this (possibly shaken) frame.
        xy = steps.centroid_to_playfield(uv, self.mapping)
        dx, dy = getattr(self.model, "shift", (0, 0))
        return Detection(True, "ball", (uv[0] + dx, uv[1] + dy), xy, up, ball.area, region)


def _intersect(a: Region, b: Region) -> Region:
    """The part of ``a`` inside ``b`` (zero-sized when none)."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    return x0, y0, max(x1 - x0, 0), max(y1 - y0, 0)


def _cut(box: Region, window: Region, shape: tuple[int, int]) -> bool:
    """Whether ``box`` reaches an edge of ``window`` that is not the frame's (``shape``)."""
    x, y, w, h = box
    wx, wy, ww, wh = window
    return (
        (x <= wx and wx > 0)
        or (y <= wy and wy > 0)
        or (x + w >= wx + ww and wx + ww < shape[1])
        or (y + h >= wy + wh and wy + wh < shape[0])
    )


def _inside(uv: tuple[float, float], shape: tuple[int, int]) -> bool:
    """Whether pixel ``uv`` lies in the frame (``shape``)."""
    return 0 <= uv[0] < shape[1] and 0 <= uv[1] < shape[0]


def _at_edge(region: Region, shape: tuple[int, int]) -> bool:
    """Whether ``region`` reaches an edge of the frame (``shape``)."""
    x, y, w, h = region
    return x <= 0 or y <= 0 or x + w >= shape[1] or y + h >= shape[0]


def _overlaps(a: Region, b: Region) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]
