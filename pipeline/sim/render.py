"""Top-down rasteriser of a pinball game into numpy images.

Two views of the same drawing:

- :func:`render_gray`: the thesis' virtual camera (section 3.4), an 84 x 84 8-bit grayscale
  image of the area around the flippers (:func:`flipper_view`), for pixel observations;
- :func:`render_rgb`: the whole table in colour, for a window to blit (``rig play``).

The static geometry is rasterised once per view into a cached background straight from the
game's pymunk space, so the picture is the collision geometry itself and follows any change
to a playfield file. Per frame only the two flippers and the ball are drawn: each flipper's
coverage mask is precomputed at ``n_angles`` angles between its stops, and the ball's disc is
rasterised in a small patch around it. Every shape is anti-aliased from its signed distance,
so a ball moving by a fraction of a pixel still changes the image.

Images are ``(height, width)`` or ``(height, width, 3)`` uint8 arrays; row 0 is the top of
the view (largest y, far end of the playfield), column 0 its left edge (smallest x).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import pymunk

from pipeline.playfield import Playfield
from pipeline.sim.flipper import bat_polygon
from pipeline.sim.game import SIDES, PinballGame

View = tuple[float, float, float, float]  # x0, x1, y0, y1 in playfield metres

# Colours (RGB). Grayscale images use their luma (ITU-R BT.601), so that the camera's
# "colour converted to 8-bit grayscale" of the thesis is literally what the pixels are.
PALETTE: dict[str, tuple[int, int, int]] = {
    "outside": (0, 0, 0),
    "playfield": (24, 34, 64),
    "wood": (150, 110, 70),
    "metal": (150, 150, 160),
    "wall": (130, 130, 140),
    "sling": (70, 40, 110),
    "rubber": (190, 190, 190),  # dimmer than the ball: the camera must tell them apart
    "bumper": (220, 120, 40),
    "target": (60, 200, 80),
    "ramp": (60, 170, 200),
    "highlight": (255, 230, 0),
    "plunger": (110, 110, 110),
    "flipper": (255, 150, 40),
    "ball": (250, 250, 255),
}
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
_CACHE_SIZE = 16
FLIPPER_VIEW_SIDE = 0.10  # m beyond each flipper pivot, sideways
FLIPPER_VIEW_BELOW = 0.08  # m below the pivots


def flipper_view(pf: Playfield) -> View:
    """The thesis' camera rectangle over the flippers, derived from the flipper pivots.

    A square that reaches ``FLIPPER_VIEW_SIDE`` beyond either pivot sideways and
    ``FLIPPER_VIEW_BELOW`` below the lower one: for the default table (pivots 0.145 m apart)
    x in [-0.10, 0.245] m, y in [-0.08, 0.265] m, the flippers, the slingshots' lower ends and
    the inlanes' exits. The margins are metric because balls and bats come in standard
    sizes: they suit any table, whatever its bats' tuning.
    """
    left, right = pf.flippers["left"].pivot, pf.flippers["right"].pivot
    x0 = min(left[0], right[0]) - FLIPPER_VIEW_SIDE
    x1 = max(left[0], right[0]) + FLIPPER_VIEW_SIDE
    y0 = min(left[1], right[1]) - FLIPPER_VIEW_BELOW
    return (x0, x1, y0, y0 + (x1 - x0))


def table_view(game: PinballGame, width: int, height: int) -> View:
    """Rectangle holding the whole cabinet, widened to ``width:height`` so pixels are square."""
    tb = game.pf.table
    x0, x1, y0, y1 = tb.x_min, tb.x_max, tb.y_min, tb.y_max
    for s in game.space.static_body.shapes:
        bb = s.bb
        x0, x1, y0, y1 = min(x0, bb.left), max(x1, bb.right), min(y0, bb.bottom), max(y1, bb.top)
    pad = 0.01
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    scale = max((x1 - x0) / width, (y1 - y0) / height)  # metres per pixel
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return (
        cx - scale * width / 2,
        cx + scale * width / 2,
        cy - scale * height / 2,
        cy + scale * height / 2,
    )


# --- signed distances on pixel grids (metres; negative inside) ---------------------------
def _sd_segment(px, py, a, b, r):
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    qx, qy = px - ax, py - ay
    ll = dx * dx + dy * dy
    h = np.clip((qx * dx + qy * dy) / ll, 0.0, 1.0) if ll > 0 else 0.0
    return np.hypot(qx - h * dx, qy - h * dy) - r


def _sd_circle(px, py, c, r):
    return np.hypot(px - c[0], py - c[1]) - r


def _sd_convex(px, py, pts):
    """Exact signed distance to a convex polygon (vertices in either winding order)."""
    pts = np.asarray(pts, dtype=np.float64)
    area = np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
    if area < 0:  # make it counter-clockwise: outward normals are then (dy, -dx)
        pts = pts[::-1]
    inside = np.full(np.shape(px), -np.inf)
    edge = np.full(np.shape(px), np.inf)
    for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        ex, ey = b[0] - a[0], b[1] - a[1]
        n = math.hypot(ex, ey)
        if n == 0:
            continue
        inside = np.maximum(inside, ((px - a[0]) * ey - (py - a[1]) * ex) / n)
        edge = np.minimum(edge, _sd_segment(px, py, a, b, 0.0))
    # Inside, the nearest edge line is the distance; outside, the nearest edge segment is:
    # the edge lines alone would give mitred corners, far too long at a flipper's thin tip.
    return np.where(inside <= 0, inside, edge)


class Renderer:
    """Draws one game's table into a fixed view: ``(x0, x1, y0, y1)`` metres onto
    ``width x height`` pixels, in grayscale (``color=False``) or RGB.

    The background comes from ``game``'s space when the renderer is built; frames may then
    be drawn for any game on the same playfield.
    """

    def __init__(
        self,
        game: PinballGame,
        view: View,
        width: int,
        height: int,
        color: bool = False,
        n_angles: int = 64,
    ):
        if width < 1 or height < 1:
            raise ValueError(f"image size {width} x {height} must be at least 1 x 1 pixels")
        x0, x1, y0, y1 = (float(v) for v in view)
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"view {view} must have x1 > x0 and y1 > y0")
        self.pf = game.pf
        self.view = (x0, x1, y0, y1)
        self.width, self.height = int(width), int(height)
        self.color = color
        self.n_angles = int(n_angles)
        self.sx = (x1 - x0) / self.width  # metres per pixel
        self.sy = (y1 - y0) / self.height
        # The anti-aliasing band: one pixel, whatever the aspect of the pixels.
        self.pix = 0.5 * (self.sx + self.sy)
        cols = x0 + (np.arange(self.width) + 0.5) * self.sx
        rows = y1 - (np.arange(self.height) + 0.5) * self.sy  # row 0 = top = largest y
        self._px, self._py = np.meshgrid(cols, rows)
        self._colors = {k: self._ink(v) for k, v in PALETTE.items()}
        self._static = self._static_layers(game)
        self._backgrounds: dict[str | None, np.ndarray] = {}
        self._bats = {s: _BatSprites(game.bats[s], self) for s in SIDES}
        self._ball_r = game.pf.ball.radius

    def _ink(self, rgb) -> np.ndarray:
        c = np.asarray(rgb, dtype=np.float32)
        return c if self.color else np.float32(c @ _LUMA)[None]

    # --- static background --------------------------------------------------------------
    def _static_layers(self, game: PinballGame) -> list[tuple[str, str, np.ndarray]]:
        """(element name, colour key, signed distance) of every static shape, in drawing order."""
        pf = game.pf
        names = game.table.names
        px, py = self._px, self._py
        tb = pf.table
        field = np.maximum.reduce([tb.x_min - px, px - tb.x_max, tb.y_min - py, py - tb.y_max])
        layers = [("", "playfield", field)]
        for s in pf.slingshots:  # the body between the rubbers is no shape: fill the triangle
            layers.append((s.name, "sling", _sd_convex(px, py, s.points)))
        walls = {w.name: w.material for w in pf.walls}
        walls.update({w.name: w.material for r in pf.ramps.values() for w in r.walls})
        slings = {s.name for s in pf.slingshots}
        bumpers = {b.name for b in pf.bumpers}
        rails = {f"{n}_rail" for n in pf.targets}
        for shape in game.space.static_body.shapes:
            name = names.get(shape, "")
            if shape.sensor:
                if name not in pf.targets:  # drain and the like: invisible
                    continue
                key = "ramp"  # a ramp entrance's mouth
            elif name in pf.targets:
                key = "target"
            elif name in slings:
                key = "rubber"
            elif name in bumpers:
                key = "bumper"
            elif name in rails:
                key = "ramp"
            elif name == "plunger":
                key = "plunger"
            else:
                key = walls.get(name, "wall")
                key = key if key in PALETTE else "wall"
            layers.append((name, key, self._sd_shape(shape)))
        return layers

    def _sd_shape(self, shape: pymunk.Shape) -> np.ndarray:
        px, py = self._px, self._py
        if isinstance(shape, pymunk.Segment):
            return _sd_segment(px, py, tuple(shape.a), tuple(shape.b), shape.radius)
        if isinstance(shape, pymunk.Circle):
            return _sd_circle(px, py, tuple(shape.offset), shape.radius)
        if isinstance(shape, pymunk.Poly):
            pts = [tuple(shape.body.local_to_world(v)) for v in shape.get_vertices()]
            return _sd_convex(px, py, pts) - shape.radius
        raise TypeError(f"cannot draw a {type(shape).__name__}")

    def coverage(self, sd: np.ndarray) -> np.ndarray:
        """Fraction of each pixel inside a shape, from its signed distance (m)."""
        return np.clip(0.5 - sd / self.pix, 0.0, 1.0).astype(np.float32)

    def background(self, highlight: str | None = None) -> np.ndarray:
        """The static table (uint8), with target ``highlight`` drawn in the highlight colour."""
        bg = self._backgrounds.get(highlight)
        if bg is None:
            shape = (self.height, self.width) + ((3,) if self.color else ())
            img = np.zeros(shape + (() if self.color else (1,)), dtype=np.float32)
            img[:] = self._colors["outside"]
            for name, key, sd in self._static:
                ink = self._colors["highlight" if name == highlight and name else key]
                cov = self.coverage(sd)[..., None]
                img += (ink - img) * cov
            bg = np.round(img).astype(np.uint8).reshape(shape)
            self._backgrounds[highlight] = bg
        return bg

    # --- per frame ------------------------------------------------------------------------
    def draw(
        self, game: PinballGame, out: np.ndarray | None = None, highlight: str | None = None
    ) -> np.ndarray:
        """Draw ``game``'s current frame: background, both flippers, the ball (if on the table).

        ``out`` (same shape and dtype as the result) is filled in place when given.
        """
        bg = self.background(highlight)
        if out is None:
            out = bg.copy()
        else:
            np.copyto(out, bg)
        img = out if self.color else out[..., None]
        for side in SIDES:
            r0, r1, c0, c1, cov = self._bats[side].mask(game.flipper_angle(side))
            _blend(img[r0:r1, c0:c1], self._colors["flipper"], cov)
        if game.ball_in_play:
            x, y = game.ball.body.position
            self._draw_disc(img, x, y, self._ball_r, self._colors["ball"])
        return out

    def _draw_disc(self, img: np.ndarray, x: float, y: float, r: float, ink) -> None:
        x0, _, _, y1 = self.view
        reach = r + self.pix
        c0 = max(0, int((x - reach - x0) / self.sx))
        c1 = min(self.width, int((x + reach - x0) / self.sx) + 1)
        r0 = max(0, int((y1 - y - reach) / self.sy))
        r1 = min(self.height, int((y1 - y + reach) / self.sy) + 1)
        if c0 >= c1 or r0 >= r1:
            return
        dx = self._px[0, c0:c1] - x
        dy = self._py[r0:r1, 0] - y
        sd = np.sqrt(dx[None, :] ** 2 + dy[:, None] ** 2) - r
        _blend(img[r0:r1, c0:c1], ink, self.coverage(sd))


def _blend(dst: np.ndarray, ink: np.ndarray, cov: np.ndarray) -> None:
    """``dst`` (uint8, H x W x C) += (ink - dst) * coverage, in place."""
    if dst.size == 0:
        return
    f = dst.astype(np.float32)
    f += (ink - f) * cov[..., None]
    np.copyto(dst, f + 0.5, casting="unsafe")


class _BatSprites:
    """Coverage masks of one flipper at ``n_angles`` angles between its stops, made on demand."""

    def __init__(self, bat, r: Renderer):
        self.r = r
        self.pivot = bat.spec.pivot
        # The bat's whole outline (blade and base circle), so the picture is what the ball
        # bounces off.
        self.outline = np.asarray(bat_polygon(bat.spec), np.float64)
        self.rounding = 0.0
        self.rest, self.up = bat.rest, bat.up
        self.masks: dict[int, tuple] = {}

    def mask(self, angle: float) -> tuple[int, int, int, int, np.ndarray]:
        n = self.r.n_angles
        u = (angle - self.rest) / (self.up - self.rest)
        k = min(n - 1, max(0, round(u * (n - 1))))
        m = self.masks.get(k)
        if m is None:
            m = self.masks[k] = self._make(self.rest + (self.up - self.rest) * k / (n - 1))
        return m

    def _make(self, angle: float):
        r = self.r
        c, s = math.cos(angle), math.sin(angle)
        ox, oy = self.outline[:, 0], self.outline[:, 1]
        pts = np.stack([self.pivot[0] + c * ox - s * oy, self.pivot[1] + s * ox + c * oy], 1)
        x0, _, _, y1 = r.view
        pad = r.pix + self.rounding
        c0 = max(0, int((pts[:, 0].min() - pad - x0) / r.sx))
        c1 = min(r.width, int((pts[:, 0].max() + pad - x0) / r.sx) + 1)
        r0 = max(0, int((y1 - pts[:, 1].max() - pad) / r.sy))
        r1 = min(r.height, int((y1 - pts[:, 1].min() + pad) / r.sy) + 1)
        if c0 >= c1 or r0 >= r1:
            return (0, 0, 0, 0, np.zeros((0, 0), np.float32))
        sd = _sd_convex(r._px[r0:r1, c0:c1], r._py[r0:r1, c0:c1], pts) - self.rounding
        return (r0, r1, c0, c1, r.coverage(sd))


# --- cached entry points -----------------------------------------------------------------
_renderers: OrderedDict[tuple, Renderer] = OrderedDict()
_table_views: dict[tuple, tuple[Playfield, View]] = {}  # few keys: one per window size


def get_renderer(
    game: PinballGame, view: View, width: int, height: int, color: bool = False
) -> Renderer:
    """A :class:`Renderer` for ``game``'s playfield, reused across calls (small LRU cache)."""
    key = (id(game.pf), tuple(float(v) for v in view), int(width), int(height), bool(color))
    r = _renderers.get(key)
    if r is None or r.pf is not game.pf:  # an id can be reused once a playfield is freed
        r = Renderer(game, view, width, height, color)
        _renderers[key] = r
        while len(_renderers) > _CACHE_SIZE:
            _renderers.popitem(last=False)
    _renderers.move_to_end(key)
    return r


def render_gray(
    game: PinballGame, view: View | None = None, width: int = 84, height: int = 84
) -> np.ndarray:
    """The virtual camera: ``(height, width)`` uint8 grayscale of ``view`` (default: the
    flipper area of :func:`flipper_view`), row 0 at the top (largest y)."""
    return get_renderer(game, view or flipper_view(game.pf), width, height).draw(game)


def render_rgb(
    game: PinballGame, width: int = 256, height: int = 570, highlight: str | None = None
) -> np.ndarray:
    """The whole table in colour: ``(height, width, 3)`` uint8, letterboxed to square pixels.

    ``highlight`` names a target to draw in the highlight colour. To blit with pygame:
    ``pygame.surfarray.blit_array(surface, img.swapaxes(0, 1))``, or
    ``pygame.image.frombuffer(img.tobytes(), (width, height), "RGB")``.
    """
    key = (id(game.pf), int(width), int(height))
    view = _table_views.get(key)
    if view is None or view[0] is not game.pf:
        view = _table_views[key] = (game.pf, table_view(game, width, height))
    r = get_renderer(game, view[1], width, height, color=True)
    return r.draw(game, highlight=highlight)
