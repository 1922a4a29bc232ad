"""Playfield art for the synthetic camera: a printed, textured playfield in playfield space.

The art is painted once into a texture aligned with the playfield frame (``res`` metres per
texel, row 0 at the far end, y_max): printed background art, lamp inserts, the table's
geometry (walls, slingshots, bumpers, targets, apron) and the ArUco fiducials. The camera
warps it through its lens once; per frame it only composes small patches.

``paint_window`` repaints any texel window with a different state (a lamp lit, a bumper
fired, a target knocked back), which is how the camera makes its per-element sprites.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.camera.fiducials import _clearance, marker_image, quiet_half_width
from pipeline.playfield import Fiducial, Playfield

SHIFT = 4  # cv2 drawing: fixed-point coordinates with 4 fractional bits
_ONE = 1 << SHIFT

# BGR colours, OpenCV's order.
COLOURS: dict[str, tuple[int, int, int]] = {
    "cabinet": (28, 34, 44),
    "wood": (70, 112, 160),
    "metal": (170, 168, 160),
    "wall": (150, 148, 140),
    "rubber": (205, 205, 200),
    "sling": (45, 40, 170),
    "bumper_skirt": (40, 40, 200),
    "bumper_cap": (210, 215, 225),
    "bumper_top": (40, 150, 230),
    "target": (30, 200, 240),
    "ramp": (200, 170, 60),
    "apron": (45, 45, 50),
    "apron_print": (200, 200, 200),
    "plunger_lane": (60, 90, 120),
    "quiet": (235, 235, 235),
    "marker": (20, 20, 20),
}
# Lamp insert colours (BGR): the lit colour; unlit is a dark tint of it.
LAMP_COLOURS = [(40, 60, 255), (40, 220, 255), (60, 230, 60), (255, 140, 40), (230, 60, 230)]


@dataclass(frozen=True)
class Lamp:
    """A lamp insert: a translucent plastic shape in the playfield lit from below."""

    name: str
    center: tuple[float, float]
    radius: float  # m, circle radius or arrow half length
    colour: tuple[int, int, int]
    shape: str = "circle"  # "circle" | "arrow"
    angle_deg: float = 90.0  # arrows point this way
    bumper: str | None = None  # a bumper's cap lamp flashes when the bumper kicks


@dataclass
class ArtState:
    """What differs from the resting table: lit lamps, fired bumpers, knocked targets."""

    lit: frozenset[str] = frozenset()
    fired: frozenset[str] = frozenset()  # bumper names whose skirt is pulled down
    knocked: frozenset[str] = frozenset()  # target names pushed back
    extra: dict = field(default_factory=dict)


def lamp_layout(pf: Playfield, fiducials: list[Fiducial], seed: int = 0) -> list[Lamp]:
    """Lamp inserts derived from the playfield: arrows and rounds in front of each target,
    a column of rounds between the flippers, and a cap lamp in each bumper.

    Inserts that would overlap a wall, a post or a fiducial's quiet zone are left out.
    """
    rng = np.random.default_rng(seed)
    lamps: list[Lamp] = []
    for name, t in sorted(pf.targets.items()):
        f = math.radians(t.facing_deg)
        ux, uy = math.cos(f), math.sin(f)
        colour = LAMP_COLOURS[int(rng.integers(len(LAMP_COLOURS)))]
        arrow = (t.center[0] + 0.075 * ux, t.center[1] + 0.075 * uy)
        lamps.append(Lamp(f"arrow_{name}", arrow, 0.018, colour, "arrow", t.facing_deg + 180))
        dot = (t.center[0] + 0.04 * ux, t.center[1] + 0.04 * uy)
        lamps.append(Lamp(f"round_{name}", dot, 0.008, colour))
    left, right = pf.flippers["left"].pivot, pf.flippers["right"].pivot
    mid = (left[0] + right[0]) / 2
    for k, y in enumerate(np.arange(0.12, 0.50, 0.055)):
        colour = LAMP_COLOURS[k % len(LAMP_COLOURS)]
        lamps.append(Lamp(f"centre_{k}", (mid, float(y) + left[1]), 0.009, colour))
    for b in pf.bumpers:
        lamps.append(
            Lamp(f"cap_{b.name}", b.center, 0.5 * b.radius, (200, 240, 255), bumper=b.name)
        )
    keep = []
    for lamp in lamps:
        p = np.array([lamp.center])
        if lamp.bumper is None and _clearance(pf, p)[0] < lamp.radius + 0.003:
            continue
        if any(
            max(abs(lamp.center[0] - f.center[0]), abs(lamp.center[1] - f.center[1]))
            < quiet_half_width(f) + lamp.radius + 0.004
            for f in fiducials
        ):
            continue
        keep.append(lamp)
    return keep


class PlayfieldArt:
    """The painted playfield texture and the painter that repaints windows of it."""

    def __init__(
        self,
        pf: Playfield,
        fiducials: list[Fiducial],
        lamps: list[Lamp],
        res: float = 0.0003,
        seed: int = 0,
        detail=None,
    ):
        """``detail`` (a :class:`~pipeline.camera.realism.ArtDetailParams`, None: none)
        adds busier print: more, smaller, higher-contrast features."""
        self.pf = pf
        self.detail = detail
        self.fiducials = fiducials
        self.lamps = lamps
        self.res = float(res)
        tb = pf.table
        pad = 0.02  # cabinet rim beyond the inner edges
        self.x0, self.y1 = tb.x_min - pad, tb.y_max + pad
        self.cols = int(math.ceil((tb.width + 2 * pad) / self.res))
        self.rows = int(math.ceil((tb.length + 2 * pad) / self.res))
        self.background = self._printed_art(seed)

    # -- coordinates ----------------------------------------------------------------------

    def to_texel(self, x, y):
        """Playfield metres -> texel (col, row) coordinates, texel centres at integers."""
        return (np.asarray(x) - self.x0) / self.res - 0.5, (
            self.y1 - np.asarray(y)
        ) / self.res - 0.5

    def window_of(self, x0: float, x1: float, y0: float, y1: float) -> tuple[int, int, int, int]:
        """Texel window (r0, r1, c0, c1) covering a playfield rectangle, clipped."""
        c0, r1 = self.to_texel(x0, y0)
        c1, r0 = self.to_texel(x1, y1)
        return (
            max(0, int(math.floor(r0)) - 2),
            min(self.rows, int(math.ceil(r1)) + 3),
            max(0, int(math.floor(c0)) - 2),
            min(self.cols, int(math.ceil(c1)) + 3),
        )

    # -- painting -------------------------------------------------------------------------

    def texture(self, state: ArtState | None = None) -> np.ndarray:
        """The whole texture (rows, cols, 3) uint8 in the given state."""
        return self.paint_window((0, self.rows, 0, self.cols), state)

    def paint_window(self, win: tuple[int, int, int, int], state: ArtState | None = None):
        """Texels ``win = (r0, r1, c0, c1)`` of the texture painted in ``state``."""
        r0, r1, c0, c1 = win
        img = np.ascontiguousarray(self.background[r0:r1, c0:c1])
        _Painter(self, img, c0, r0, state or ArtState()).paint()
        return img

    def _printed_art(self, seed: int) -> np.ndarray:
        """Printed playfield art: coloured zones, rays, discs and fine grain, from ``seed``."""
        rng = np.random.default_rng(seed)
        h, w = self.rows, self.cols
        # Low-frequency colour variation on a ~4 cm grid, smoothly upsampled.
        coarse = rng.normal(0.0, 1.0, (max(2, h // 130), max(2, w // 130), 3)).astype(np.float32)
        tint = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        base = np.array([110, 50, 30], np.float32)  # deep blue print
        img = np.clip(base + 22.0 * tint, 0, 255).astype(np.uint8)
        # Rays from a point above the flippers, like a sunburst print.
        cx, cy = self.to_texel(0.075, 0.45)
        rays = 18
        for k in range(rays):
            if k % 2:
                continue
            a0, a1 = 2 * math.pi * k / rays, 2 * math.pi * (k + 1) / rays
            far = 4 * max(h, w)
            pts = np.array(
                [
                    [cx, cy],
                    [cx + far * math.cos(a0), cy + far * math.sin(a0)],
                    [cx + far * math.cos(a1), cy + far * math.sin(a1)],
                ]
            )
            overlay = img.copy()
            cv2.fillPoly(
                overlay, [(pts * _ONE).astype(np.int32)], (140, 70, 60), cv2.LINE_AA, SHIFT
            )
            cv2.addWeighted(overlay, 0.45, img, 0.55, 0, dst=img)
        # Discs of colour: characters, logos; big and soft-edged like a print.
        for _ in range(14):
            x = rng.uniform(self.pf.table.x_min, self.pf.table.x_max)
            y = rng.uniform(self.pf.table.y_min, self.pf.table.y_max)
            r = rng.uniform(0.02, 0.07) / self.res
            colour = tuple(int(c) for c in rng.integers(40, 200, 3))
            tx, ty = self.to_texel(x, y)
            overlay = img.copy()
            cv2.circle(
                overlay,
                (int(tx * _ONE), int(ty * _ONE)),
                int(r * _ONE),
                colour,
                -1,
                cv2.LINE_AA,
                SHIFT,
            )
            cv2.addWeighted(overlay, 0.35, img, 0.65, 0, dst=img)
        # Fine grain of the print and the wood under it.
        grain = rng.normal(0.0, 5.0, (h, w, 1)).astype(np.float32)
        img = np.clip(img.astype(np.float32) + grain, 0, 255).astype(np.uint8)
        if self.detail is not None and self.detail.features_per_m2 > 0:
            self._busy_print(img, np.random.default_rng([seed, 1]))
        # The cabinet beyond the playfield's inner edges.
        tb = self.pf.table
        c0, r1 = self.to_texel(tb.x_min, tb.y_min)
        c1, r0 = self.to_texel(tb.x_max, tb.y_max)
        mask = np.ones((h, w), bool)
        mask[
            max(0, int(round(r0))) : int(round(r1)) + 1, max(0, int(round(c0))) : int(round(c1)) + 1
        ] = False
        img[mask] = COLOURS["cabinet"]
        return img

    def _busy_print(self, img: np.ndarray, rng: np.random.Generator) -> None:
        """Small high-contrast print features (dots, rings, bars, stars, lettering-like
        blocks), ``detail.features_per_m2`` of them, sized within ``detail.size_m``: the busy
        art of a real machine, which the ball's mirror and the background model must cope
        with. Drawn opaque and anti-aliased: print is ink, not a tint."""
        tb = self.pf.table
        n = int(round(self.detail.features_per_m2 * tb.width * tb.length))
        lo, hi = self.detail.size_m
        palette = np.array([(20, 20, 20), (240, 240, 240), (30, 220, 250), (40, 40, 220),
                            (220, 200, 40), (60, 200, 60), (200, 60, 200)], np.int32)  # fmt: skip
        for _ in range(n):
            x, y = rng.uniform(tb.x_min, tb.x_max), rng.uniform(tb.y_min, tb.y_max)
            size = rng.uniform(lo, hi) / self.res
            colour = tuple(int(c) for c in palette[rng.integers(len(palette))])
            kind = int(rng.integers(5))
            tx, ty = self.to_texel(x, y)
            c = np.array([tx, ty])
            a = rng.uniform(0, math.pi)
            u, v = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
            if kind == 0:  # dot
                pts = None
                cv2.circle(img, tuple(int(q) for q in c * _ONE), int(size / 2 * _ONE), colour,
                           -1, cv2.LINE_AA, SHIFT)  # fmt: skip
            elif kind == 1:  # ring
                pts = None
                cv2.circle(img, tuple(int(q) for q in c * _ONE), int(size / 2 * _ONE), colour,
                           max(1, int(size / 6)), cv2.LINE_AA, SHIFT)  # fmt: skip
            elif kind == 2:  # bar
                pts = [c + s1 * u * size / 2 + s2 * v * size / 8
                       for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1))]  # fmt: skip
            elif kind == 3:  # five-pointed star
                k = np.arange(10)
                rad = np.where(k % 2 == 0, size / 2, size / 5)
                ang = a + k * math.pi / 5
                pts = list(c + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]))
            else:  # a block of lettering: a row of small bars
                pts = None
                for j in range(int(rng.integers(3, 7))):
                    o = c + u * (j - 2) * size * 0.3
                    q = [o + s1 * u * size * 0.1 + s2 * v * size * 0.2
                         for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1))]  # fmt: skip
                    cv2.fillPoly(img, [(np.array(q) * _ONE).astype(np.int32)], colour,
                                 cv2.LINE_AA, SHIFT)  # fmt: skip
            if pts is not None:
                cv2.fillPoly(img, [(np.array(pts) * _ONE).astype(np.int32)], colour,
                             cv2.LINE_AA, SHIFT)  # fmt: skip


class _Painter:
    """Draws the table's elements into one texel window (``img`` starts at col c0, row r0)."""

    def __init__(self, art: PlayfieldArt, img: np.ndarray, c0: int, r0: int, state: ArtState):
        self.art, self.img, self.c0, self.r0, self.state = art, img, c0, r0, state

    def pts(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        c, r = self.art.to_texel(p[:, 0], p[:, 1])
        return (np.column_stack([c - self.c0, r - self.r0]) * _ONE).round().astype(np.int32)

    def length(self, metres: float) -> int:
        return max(1, int(round(metres / self.art.res)))

    def poly(self, points, colour, closed=True) -> None:
        cv2.fillPoly(self.img, [self.pts(points)], colour, cv2.LINE_AA, SHIFT)

    def line(self, points, colour, thickness_m: float) -> None:
        cv2.polylines(
            self.img,
            [self.pts(points)],
            False,
            colour,
            self.length(thickness_m),
            cv2.LINE_AA,
            SHIFT,
        )

    def circle(self, centre, radius_m: float, colour, thickness_m: float | None = None) -> None:
        (c,) = self.pts([centre])
        t = -1 if thickness_m is None else self.length(thickness_m)
        r = int(round(radius_m / self.art.res * _ONE))
        cv2.circle(self.img, (int(c[0]), int(c[1])), r, colour, t, cv2.LINE_AA, SHIFT)

    def paint(self) -> None:
        pf, st = self.art.pf, self.state
        tb = pf.table
        # Apron: the plastic cover below the apron walls, with a printed band.
        aprons = [w for w in pf.walls if w.name.startswith("apron")]
        if aprons:
            top = max(max(p[1] for p in w.points) for w in aprons)
            self.poly(
                [(tb.x_min, tb.y_min), (tb.x_max, tb.y_min), (tb.x_max, top), (tb.x_min, top)],
                COLOURS["apron"],
            )
            band = top - 0.025
            self.line(
                [(tb.x_min + 0.02, band), (tb.x_max - 0.06, band)], COLOURS["apron_print"], 0.004
            )
        lane = pf.plunger
        lx = lane.ball_rest[0]
        self.poly(
            [
                (lx - lane.lane_width / 2, tb.y_min),
                (lx + lane.lane_width / 2, tb.y_min),
                (lx + lane.lane_width / 2, tb.y_max * 0.6),
                (lx - lane.lane_width / 2, tb.y_max * 0.6),
            ],
            COLOURS["plunger_lane"],
        )
        for lamp in self.art.lamps:
            self.lamp(lamp, lamp.name in st.lit)
        for f in self.art.fiducials:
            self.fiducial(f)
        for s in pf.slingshots:
            self.poly(s.points, COLOURS["sling"])
            i, j = s.kick_edge
            self.line([s.points[i], s.points[j]], COLOURS["rubber"], 0.008)
            for p in s.points:
                self.circle(p, 0.005, COLOURS["rubber"])
        for r in pf.ramps.values():
            for w in r.walls:
                self.line(w.points, COLOURS["ramp"], w.thickness)
        for w in pf.walls:
            key = w.material if w.material in COLOURS else "wall"
            self.line(w.points, COLOURS[key], w.thickness)
        for g in pf.gates:
            self.line(g.points, COLOURS["metal"], 0.003)
        for b in pf.bumpers:
            # A kick pulls the skirt down: from above it shrinks and darkens a little.
            fired = b.name in st.fired
            skirt = b.radius * (1.28 if not fired else 1.18)
            self.circle(b.center, skirt, COLOURS["bumper_skirt"] if not fired else (30, 30, 150))
            self.circle(b.center, b.radius, COLOURS["bumper_cap"])
            self.circle(b.center, 0.75 * b.radius, COLOURS["bumper_top"], 0.003)
            lamp = next((lp for lp in self.art.lamps if lp.bumper == b.name), None)
            if lamp is not None:
                self.lamp(lamp, lamp.name in st.lit)
        for name, t in pf.targets.items():
            f = math.radians(t.facing_deg)
            nx, ny = math.cos(f), math.sin(f)
            ex, ey = -ny * t.width / 2, nx * t.width / 2
            # A hit knocks the face 2 mm back along its normal for a few frames.
            back = 0.002 if name in st.knocked else 0.0
            cx, cy = t.center[0] - back * nx, t.center[1] - back * ny
            depth = 0.006
            colour = COLOURS["target"] if t.kind == "stand" else COLOURS["ramp"]
            self.poly(
                [
                    (cx - ex, cy - ey),
                    (cx + ex, cy + ey),
                    (cx + ex - depth * nx, cy + ey - depth * ny),
                    (cx - ex - depth * nx, cy - ey - depth * ny),
                ],
                colour,
            )

    def lamp(self, lamp: Lamp, lit: bool) -> None:
        col = np.array(lamp.colour, np.float64)
        colour = tuple(int(v) for v in (np.minimum(255, col * 0.9 + 60) if lit else col * 0.3 + 10))
        if lamp.shape == "arrow":
            a = math.radians(lamp.angle_deg)
            ux, uy, vx, vy = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
            x, y, r = lamp.center[0], lamp.center[1], lamp.radius
            self.poly(
                [
                    (x + r * ux, y + r * uy),
                    (x - r * ux + 0.6 * r * vx, y - r * uy + 0.6 * r * vy),
                    (x - 0.5 * r * ux, y - 0.5 * r * uy),
                    (x - r * ux - 0.6 * r * vx, y - r * uy - 0.6 * r * vy),
                ],
                colour,
            )
        else:
            self.circle(lamp.center, lamp.radius, colour)
            if lit:  # the bulb's hot core
                self.circle(lamp.center, 0.4 * lamp.radius, (250, 250, 250))

    def fiducial(self, f: Fiducial) -> None:
        # The white quiet zone, then the marker warped onto its square (any angle).
        q = quiet_half_width(f)
        c0, r0 = self.art.to_texel(f.center[0] - 1.5 * q, f.center[1] + 1.5 * q)
        c1, r1 = self.art.to_texel(f.center[0] + 1.5 * q, f.center[1] - 1.5 * q)
        h, w = self.img.shape[:2]
        if c1 < self.c0 or c0 > self.c0 + w or r1 < self.r0 or r0 > self.r0 + h:
            return  # the marker lies outside this window: skip the costly warp
        a = math.radians(f.angle_deg)
        ex, ey = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        c = np.asarray(f.center)
        self.poly(
            [c - q * ex + q * ey, c + q * ex + q * ey, c + q * ex - q * ey, c - q * ex - q * ey],
            COLOURS["quiet"],
        )
        side_texels = f.size / self.art.res
        over = 8  # the marker is drawn 8x finer, pre-blurred, then warped down: no aliasing
        n = int(math.ceil(side_texels)) * over
        marker = marker_image(f.id, n)
        marker = cv2.GaussianBlur(marker, (0, 0), 0.45 * over)
        # Marker pixel (i, j) centre -> playfield -> window texel (affine: rotation + scale).
        h = f.size / 2
        corners_m = np.array([c - h * ex + h * ey, c + h * ex + h * ey, c - h * ex - h * ey])
        src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [-0.5, n - 0.5]], np.float32)
        tc, tr = self.art.to_texel(corners_m[:, 0], corners_m[:, 1])
        dst = np.column_stack([tc - self.c0, tr - self.r0]).astype(np.float32)
        # src are the marker image's outer pixel edges, dst the same edges in window texels.
        m = cv2.getAffineTransform(src, dst)
        bw = cv2.cvtColor(marker, cv2.COLOR_GRAY2BGR)
        lo, hi = np.array(COLOURS["marker"], np.float32), np.array(COLOURS["quiet"], np.float32)
        ink = (lo + (hi - lo) * (bw.astype(np.float32) / 255.0)).astype(np.uint8)
        cv2.warpAffine(
            ink,
            m,
            (self.img.shape[1], self.img.shape[0]),
            dst=self.img,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
