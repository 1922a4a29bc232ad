"""The synthetic overhead camera: the simulator as the thesis' camera sees it, with exact truth.

It reproduces what makes perception hard on a real playfield (thesis 4.2): printed art with
lamp inserts, lamps that blink and general illumination (GI) whose colour drifts, moving
parts (bumper skirts, targets knocked back), a chrome ball that mirrors its surroundings and
the lights, shadows whose shape follows the ball's position under the lights, glare, motion
blur over the exposure, sensor noise, a wide-angle lens and camera shake after hard impacts.

Speed comes from doing everything static once. The painted playfield (``art``) is warped
through the lens into one canvas a few pixels larger than the frame; each lamp's lit-minus-
unlit look, each moving part's other pose and each flipper angle are small sprites with their
boxes. A frame is then one colour transform of a shifted canvas window (GI and shake in one
pass), a few sprite adds, the ball and its shadow in a small patch, and noise added from a
precomputed bank at a random offset.
"""

from __future__ import annotations

import math
import os
import time
from collections import OrderedDict
from contextlib import contextmanager

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.camera import art as art_mod
from pipeline.camera import realism as rl
from pipeline.camera.art import ArtState, PlayfieldArt, lamp_layout
from pipeline.camera.fiducials import fiducials_of
from pipeline.camera.frame import Frame, FrameTruth
from pipeline.camera.model import CameraModel
from pipeline.camera.overhead import OverheadCameraParams, lower_playfield_box, overhead_camera
from pipeline.playfield import Playfield, load_playfield
from pipeline.sim import events as ev
from pipeline.sim.flipper import bat_polygon
from pipeline.sim.render import _sd_convex

SIDES = ("left", "right")


class Light(BaseModel):
    """A lamp above the playfield: casts the ball's shadow, glints on it, glares off the wax."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    xyz: tuple[float, float, float]  # playfield frame, m (z up, towards the camera)
    intensity: float = Field(1.0, ge=0)


class SyntheticCameraParams(BaseModel):
    """Everything the synthetic camera can vary (params.yaml ``camera.synthetic``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: int = Field(2048, ge=64)
    height: int = Field(1140, ge=64)
    fps: float = Field(50.0, gt=0, le=1000)
    exposure_s: float = Field(0.001, ge=0)
    clock_offset_s: float = 1000.0  # camera clock at simulation time 0
    overhead: OverheadCameraParams = OverheadCameraParams()
    # Sensor noise (Gaussian, grey levels) and the bank of noise frames it is cut from.
    noise_sigma: float = Field(2.0, ge=0)
    # Shake: a hard impact (ball velocity change >= shake_impact_mps between frames, or a
    # kick) shakes the whole image by up to shake_px, a damped oscillation.
    shake_px: float = Field(1.5, ge=0, le=8)
    shake_impact_mps: float = Field(1.2, gt=0)
    shake_decay_s: float = Field(0.06, gt=0)
    shake_hz: float = Field(22.0, gt=0)
    # General illumination: a slow colour drift, relative amplitude per channel (B, G, R).
    gi_amplitude: float = Field(0.12, ge=0, lt=1)
    gi_periods_s: tuple[float, float, float] = (7.0, 11.0, 5.0)
    # Lamps: each blinks with a period and duty cycle drawn from these ranges (seeded).
    lamp_period_s: tuple[float, float] = (0.3, 1.6)
    lamp_duty: tuple[float, float] = (0.3, 0.7)
    lamp_glow: float = Field(0.6, ge=0)  # halo strength around a lit insert
    moving_part_s: float = Field(0.06, ge=0)  # how long a skirt / target stays displaced
    # Lights above the table; None: two derived from the playfield (see default_lights).
    lights: list[Light] | None = None
    shadow_strength: float = Field(0.55, ge=0, le=1)
    shadow_softness_m: float = Field(0.003, gt=0)
    glare_strength: float = Field(70.0, ge=0)  # grey levels at a glare spot's centre
    glare_radius_m: float = Field(0.03, gt=0)
    ball_reflectivity: float = Field(0.85, ge=0, le=1)
    motion_blur: bool = True
    flipper_angles: int = Field(96, ge=2)  # quantised flipper sprites between the stops
    # Resolution of the painted playfield; None: 1/1.6 of a pixel at the image centre.
    texel_m: float | None = Field(None, gt=0)
    art_seed: int = 0  # the print; ``seed`` of the camera drives lamps, noise, shake
    # What a real camera adds (pipeline/camera/realism.py): all off by default; the preset
    # "realistic" lays rl.REALISTIC under the keys given here.
    preset: rl.Preset = "none"
    realism: rl.RealismParams = rl.RealismParams()

    @model_validator(mode="before")
    @classmethod
    def _preset(cls, data):
        return rl.preset_values(data) if isinstance(data, dict) else data

    @model_validator(mode="after")
    def _check(self) -> SyntheticCameraParams:
        if self.exposure_s > 1.0 / self.fps:
            raise ValueError(
                f"exposure_s {self.exposure_s} exceeds the frame period "
                f"1/fps = {1 / self.fps:.4f} s: shorten the exposure or lower fps"
            )
        if not 0 < self.lamp_period_s[0] <= self.lamp_period_s[1]:
            raise ValueError("lamp_period_s must be (low, high) with 0 < low <= high")
        if not 0 <= self.lamp_duty[0] <= self.lamp_duty[1] <= 1:
            raise ValueError("lamp_duty must be (low, high) within 0..1")
        return self


def camera_params(path, camera_hz: float, size: tuple[int, int] | None = None):
    """params.yaml ``camera:`` of the file ``path`` at the loop's ``camera_hz`` (the
    simulated machine's camera, for the stages and ``rig ... --camera sim`` alike);
    ``size`` (W, H) renders it smaller (the lens keeps its field of view)."""
    from pipeline.params import read_params, validate

    raw = dict(read_params(path).get("camera", {}) or {})
    if "fps" in raw:
        raise ValueError(f"{path}: key 'camera.fps' is the loop's: set loop.camera_hz instead")
    raw["fps"] = camera_hz
    if size is not None:
        raw["width"], raw["height"] = size
    return validate(raw, "camera", SyntheticCameraParams, path)


def default_lights(pf: Playfield) -> list[Light]:
    """Two lamps over the lower playfield, off to either side, 0.5-0.6 m up: the shadow
    stretches and turns as the ball moves between them."""
    x0, x1, y0, y1 = lower_playfield_box(pf)
    return [
        Light(xyz=(x0 + 0.2 * (x1 - x0), y0 + 0.3 * (y1 - y0), 0.5), intensity=1.0),
        Light(xyz=(x1 - 0.15 * (x1 - x0), y0 + 0.8 * (y1 - y0), 0.6), intensity=0.7),
    ]


# --- the lens: per-canvas-pixel rays and playfield points, cached per camera ------------
class _Lens:
    """Rays (normalised x/z, y/z) and playfield points (z = 0) of every canvas pixel.

    The canvas is the frame plus ``margin`` pixels on each side (room for shake): canvas
    pixel (i, j) is frame pixel (u, v) = (j - margin, i - margin).
    """

    def __init__(self, cam: CameraModel, margin: int):
        self.cam, self.margin = cam, margin
        w, h = cam.image_width + 2 * margin, cam.image_height + 2 * margin
        self.shape = (h, w)
        u, v = np.meshgrid(
            np.arange(w, dtype=np.float64) - margin, np.arange(h, dtype=np.float64) - margin
        )
        rays = cam.undistort_points(np.column_stack([u.ravel(), v.ravel()]), normalised=True)
        self.xn = rays[:, 0].reshape(h, w).astype(np.float32)
        self.yn = rays[:, 1].reshape(h, w).astype(np.float32)
        r, _ = cv2.Rodrigues(cam.rvec)
        self.r = r
        self.t = cam.tvec.copy()
        self.centre = -r.T @ self.t  # camera centre in the playfield frame
        d = rays @ r[:2, :] + r[2, :]  # R^T (xn, yn, 1): ray directions in the playfield frame
        s = -self.centre[2] / d[:, 2]
        self.x = (self.centre[0] + s * d[:, 0]).reshape(h, w).astype(np.float32)
        self.y = (self.centre[1] + s * d[:, 1]).reshape(h, w).astype(np.float32)
        self.f = float(np.sqrt(cam.camera_matrix[0, 0] * cam.camera_matrix[1, 1]))

    def project(self, pts: np.ndarray) -> np.ndarray:
        """(N, 3) playfield points -> (N, 2) canvas pixel coordinates (x = col, y = row)."""
        return self.cam.project(pts) + self.margin

    def box(self, pts3: np.ndarray, pad: float) -> tuple[int, int, int, int] | None:
        """Canvas rows/cols (r0, r1, c0, c1) around projected points, padded, clipped."""
        uv = self.project(pts3)
        h, w = self.shape
        c0 = max(0, int(math.floor(uv[:, 0].min() - pad)))
        c1 = min(w, int(math.ceil(uv[:, 0].max() + pad)) + 1)
        r0 = max(0, int(math.floor(uv[:, 1].min() - pad)))
        r1 = min(h, int(math.ceil(uv[:, 1].max() + pad)) + 1)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1


_LENSES: OrderedDict[tuple, _Lens] = OrderedDict()


def _lens(cam: CameraModel, margin: int) -> _Lens:
    key = (
        cam.image_width,
        cam.image_height,
        cam.camera_matrix.tobytes(),
        cam.distortion_coefficients.tobytes(),
        cam.rvec.tobytes(),
        cam.tvec.tobytes(),
        margin,
    )
    lens = _LENSES.get(key)
    if lens is None:
        lens = _LENSES[key] = _Lens(cam, margin)
        while len(_LENSES) > 2:  # a full-size lens holds ~40 MB
            _LENSES.popitem(last=False)
    _LENSES.move_to_end(key)
    return lens


class _Sprite:
    """A small image patch at canvas rows r0:r1, cols c0:c1."""

    __slots__ = ("r0", "r1", "c0", "c1", "data", "alpha")

    def __init__(self, box, data, alpha=None):
        self.r0, self.r1, self.c0, self.c1 = box
        self.data, self.alpha = data, alpha


class SyntheticCamera:
    """Renders a :class:`~pipeline.sim.game.PinballGame` as the overhead camera sees it.

    ``model`` defaults to :func:`~pipeline.camera.overhead.overhead_camera` of
    ``params.overhead`` at ``params.width x params.height``; ``seed`` drives the lamps'
    blink patterns, the noise and the shake, so equal seeds and equal games give equal frames.
    """

    def __init__(
        self,
        playfield: Playfield | str,
        params: SyntheticCameraParams | None = None,
        model: CameraModel | None = None,
        seed: int = 0,
    ):
        self.pf = playfield if isinstance(playfield, Playfield) else load_playfield(playfield)
        self.params = p = params or SyntheticCameraParams()
        if model is None:
            model = overhead_camera(self.pf, p.width, p.height, p.overhead)
        if model.image_size != (p.width, p.height):
            raise ValueError(
                f"camera model is {model.image_width}x{model.image_height} but params ask for "
                f"{p.width}x{p.height}: make them agree"
            )
        if model.rvec is None:
            raise ValueError(
                "the synthetic camera needs a posed model (rvec/tvec above the playfield)"
            )
        self.model = model
        self.seed = int(seed)
        self.margin = int(math.ceil(p.shake_px)) + 1
        self.lens = _lens(model, self.margin)
        self.fiducials = fiducials_of(self.pf)
        self.lamps = lamp_layout(self.pf, self.fiducials, seed=p.art_seed)
        self.lights = p.lights if p.lights is not None else default_lights(self.pf)
        texel = p.texel_m if p.texel_m is not None else self._m_per_px() / 1.6
        self.art = PlayfieldArt(
            self.pf, self.fiducials, self.lamps, texel, p.art_seed, detail=p.realism.art
        )
        self._build()
        rng = np.random.default_rng(self.seed)
        # Blink pattern of each lamp: period, duty, phase (bumper caps flash on kicks only).
        n = len(self.lamps)
        self._lamp_period = rng.uniform(*p.lamp_period_s, n)
        self._lamp_duty = rng.uniform(*p.lamp_duty, n)
        self._lamp_phase = rng.uniform(0, 1, n) * self._lamp_period
        self._gi_phase = rng.uniform(0, 2 * math.pi, 3)
        self._noise_rng = np.random.default_rng(rng.integers(2**63))
        self._make_noise_bank(rng)
        self._set_up_realism()
        self.reset()

    # --- set-up --------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the last game: counter 0, no shake, no displaced parts."""
        self.counter = 0
        self._game_id: int | None = None
        self._events: list | None = None
        self._events_seen = 0
        self._last_v: tuple[float, float, float] | None = None  # (t, vx, vy)
        self._shake: tuple[float, float, np.ndarray] | None = None  # (t0, amplitude, dir)
        self._until: dict[str, float] = {}  # bumper/target name -> displaced until t
        if self._finish is not None:
            self._finish.new_sequence()

    def reseed(self, seed: int) -> None:
        """``reset`` and restart the noise and shake stream from ``seed`` (lamp patterns and
        art stay): a sequence's frames then depend on that sequence alone."""
        self.reset()
        self._noise_rng = np.random.default_rng(seed)

    def _build(self) -> None:
        p, lens, a = self.params, self.lens, self.art
        tex = a.texture()
        # Anti-aliasing: a texel is smaller than a pixel; blur to about one pixel first.
        sigma = max(0.3, 0.5 * self._m_per_px() / a.res)
        self._blur = sigma
        tex = cv2.GaussianBlur(tex, (0, 0), sigma)
        self._tex_maps = a.to_texel(lens.x, lens.y)
        mx, my = (m.astype(np.float32) for m in self._tex_maps)
        self._mx, self._my = mx, my
        base = cv2.remap(
            tex,
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=art_mod.COLOURS["cabinet"],
        )
        plain = base.copy()
        self._add_glare(base)
        self.base = base
        # Lamps: lit-minus-unlit, plus a halo, as additive sprites (a lamp is its own light).
        self._lamp_sprites = []
        for lamp in self.lamps:
            reach = lamp.radius * 3.0
            box, win = self._boxes(lamp.center, reach)
            if box is None:
                self._lamp_sprites.append(None)
                continue
            on = self._warp_window(win, box, ArtState(lit=frozenset([lamp.name])))
            off = self._warp_window(win, box, ArtState())
            diff = np.clip(on.astype(np.float32) - off.astype(np.float32), 0, 255)
            r0, r1, c0, c1 = box
            d2 = (lens.x[r0:r1, c0:c1] - lamp.center[0]) ** 2 + (
                lens.y[r0:r1, c0:c1] - lamp.center[1]
            ) ** 2
            halo = np.exp(-d2 / (2 * (1.1 * lamp.radius) ** 2))[..., None]
            diff += p.lamp_glow * halo * np.array(lamp.colour, np.float32)
            self._lamp_sprites.append(_Sprite(box, np.clip(diff, 0, 255).astype(np.uint8)))
        # Moving parts: the other pose of each bumper skirt and target, pre-GI patches.
        self._parts: dict[str, _Sprite] = {}
        for b in self.pf.bumpers:
            box, win = self._boxes(b.center, 1.5 * b.radius)
            if box is not None:
                self._parts[b.name] = _Sprite(
                    box, self._warp_window(win, box, ArtState(fired=frozenset([b.name])))
                )
        for name, t in self.pf.targets.items():
            box, win = self._boxes(t.center, t.width)
            if box is not None:
                self._parts[name] = _Sprite(
                    box, self._warp_window(win, box, ArtState(knocked=frozenset([name])))
                )
        for part in self._parts.values():  # the glare lies on the moved parts as well
            box = (slice(part.r0, part.r1), slice(part.c0, part.c1))
            cv2.add(part.data, cv2.subtract(base[box], plain[box]), dst=part.data)
        del plain
        self._cap_lamp = {lp.bumper: i for i, lp in enumerate(self.lamps) if lp.bumper}
        self._flipper_cache: dict[tuple[str, int], _Sprite | None] = {}

    def _m_per_px(self) -> float:
        k = self.model.camera_matrix
        depth = abs(self.lens.t[2])
        return depth / math.sqrt(k[0, 0] * k[1, 1])

    def _boxes(self, centre, reach: float):
        """Canvas box and texel window around a playfield point, ``reach`` metres each way."""
        cx, cy = centre
        pts = np.array(
            [[cx + dx, cy + dy, 0.0] for dx in (-reach, 0, reach) for dy in (-reach, 0, reach)]
        )
        box = self.lens.box(pts, pad=3)
        pad = reach + 4 * self._m_per_px()
        win = self.art.window_of(cx - pad, cx + pad, cy - pad, cy + pad)
        return box, win

    def _warp_window(self, win, box, state: ArtState) -> np.ndarray:
        """Texel window painted in ``state``, blurred and warped into canvas ``box``."""
        r0, r1, c0, c1 = win
        img = self.art.paint_window(win, state)
        img = cv2.GaussianBlur(img, (0, 0), self._blur)
        b0, b1, d0, d1 = box
        mx = self._mx[b0:b1, d0:d1] - c0
        my = self._my[b0:b1, d0:d1] - r0
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _add_glare(self, base: np.ndarray) -> None:
        """Specular glare of each light off the waxed playfield, where the camera sees it."""
        p, lens = self.params, self.lens
        if p.glare_strength <= 0:
            return
        c = lens.centre
        for light in self.lights:
            lx, ly, lz = light.xyz
            # Mirror point on the plane: the light's reflection is seen along camera -> P.
            gx = (c[0] * lz + lx * c[2]) / (c[2] + lz)
            gy = (c[1] * lz + ly * c[2]) / (c[2] + lz)
            reach = 3 * p.glare_radius_m
            pts = np.array(
                [[gx + dx, gy + dy, 0.0] for dx in (-reach, reach) for dy in (-reach, reach)]
            )
            box = lens.box(pts, pad=2)
            if box is None:
                continue
            r0, r1, c0, c1 = box
            # Stretched along the line to the camera's foot: glare smears towards the viewer.
            dx = lens.x[r0:r1, c0:c1] - gx
            dy = lens.y[r0:r1, c0:c1] - gy
            ang = math.atan2(gy - c[1], gx - c[0])
            along = dx * math.cos(ang) + dy * math.sin(ang)
            across = -dx * math.sin(ang) + dy * math.cos(ang)
            rr = (along / (1.8 * p.glare_radius_m)) ** 2 + (across / p.glare_radius_m) ** 2
            g = p.glare_strength * light.intensity * np.exp(-rr)[..., None]
            add = np.clip(g * np.array([1.0, 0.97, 0.92], np.float32), 0, 255).astype(np.uint8)
            cv2.add(base[r0:r1, c0:c1], add, dst=base[r0:r1, c0:c1])

    def _set_up_realism(self) -> None:
        """What the realism knobs need, from a stream of their own (``seed``'s lamps, noise
        and shake draws stay as they were): game-light sprites, the finish, the hands."""
        p, real = self.params, self.params.realism
        rng = np.random.default_rng([self.seed, 27])
        self._finish = None
        if real.finishes:
            self._finish = rl.Finish(
                real, p.width, p.height, p.fps, p.exposure_s, int(rng.integers(2**31))
            )
        gl = real.game_lights
        # Where each element that the game reports a hit or a kick on stands.
        places = {name: t.center for name, t in self.pf.targets.items()}
        places.update({b.name: b.center for b in self.pf.bumpers})
        places.update(
            {s.name: tuple(np.mean(np.asarray(s.points), axis=0)) for s in self.pf.slingshots}
        )
        self._near_lamps: dict[str, list[str]] = {}
        if gl.insert_hold_s > 0:
            for name, xy in places.items():
                self._near_lamps[name] = [
                    f"insert:{i}"
                    for i, lamp in enumerate(self.lamps)
                    if math.dist(lamp.center, xy) <= gl.insert_reach_m
                ]
        self._insert_key = {f"insert:{i}": i for i in range(len(self.lamps))}
        self._flashers: dict[str, _Sprite] = {}
        if gl.flasher_s > 0 and gl.flasher_gain > 0:
            for name, (fx, fy) in places.items():
                box, _ = self._boxes((fx, fy), 2.5 * gl.flasher_radius_m)
                if box is None:
                    continue
                r0, r1, c0, c1 = box
                d2 = (self.lens.x[r0:r1, c0:c1] - fx) ** 2 + (self.lens.y[r0:r1, c0:c1] - fy) ** 2
                pool = gl.flasher_gain * np.exp(-0.5 * d2 / gl.flasher_radius_m**2)
                # A flasher adds light to the print under it: the lit table, brighter.
                add = self.base[r0:r1, c0:c1].astype(np.float32) * pool[..., None]
                self._flashers[f"flash:{name}"] = _Sprite(
                    box, np.clip(add + 0.5, 0, 255).astype(np.uint8)
                )
        if real.mirror.enabled:
            # The print's mean colour at a 4 cm scale, on a small grid (frame pixels / scale).
            self._env_scale = 8
            m = self.margin
            h, w = self.params.height, self.params.width
            small = cv2.resize(
                self.base[m : m + h, m : m + w],
                (max(1, w // self._env_scale), max(1, h // self._env_scale)),
                interpolation=cv2.INTER_AREA,
            )
            sigma = 0.04 / self._m_per_px() / self._env_scale
            self._env_mean = cv2.GaussianBlur(small, (0, 0), max(sigma, 0.5))
        self._hand_phase = rng.uniform(0, max(real.hands.period_s, 1e-9), 2)
        # Sleeves: dark cloth of some colour, one per side.
        self._sleeves = tuple(tuple(int(c) for c in rng.integers(25, 110, 3)) for _ in range(2))

    def _make_noise_bank(self, rng: np.random.Generator) -> None:
        p = self.params
        self._noise = None
        if p.noise_sigma <= 0:
            return
        slack = 48
        shape = (p.height + slack, p.width + slack, 3)
        n = rng.normal(0.0, p.noise_sigma, shape).astype(np.float32)
        self._noise = (
            np.clip(n, 0, 255).astype(np.uint8),
            np.clip(-n, 0, 255).astype(np.uint8),
            slack,
        )

    # --- per-frame ingredients ------------------------------------------------------------
    def gi_colour(self, t_cam: float) -> np.ndarray:
        """Per-channel (B, G, R) gain of the general illumination at camera time ``t_cam``."""
        p = self.params
        per = np.asarray(p.gi_periods_s)
        return (
            1.0
            + p.gi_amplitude * np.sin(2 * math.pi * t_cam / per + self._gi_phase)
            - p.gi_amplitude / 2
        )

    def lamps_lit(self, t_cam: float) -> np.ndarray:
        """Boolean per lamp: lit at camera time ``t_cam`` (bumper caps: only when fired)."""
        frac = np.mod(t_cam + self._lamp_phase, self._lamp_period) / self._lamp_period
        lit = frac < self._lamp_duty
        for i in self._cap_lamp.values():
            lit[i] = False
        return lit

    def _flipper_sprite(self, side: str, angle: float) -> _Sprite | None:
        f = self.pf.flippers[side]
        rest, up = math.radians(f.rest_deg), math.radians(f.up_deg)
        n = self.params.flipper_angles
        k = min(n - 1, max(0, round((angle - rest) / (up - rest) * (n - 1))))
        key = (side, k)
        if key in self._flipper_cache:
            return self._flipper_cache[key]
        a = rest + (up - rest) * k / (n - 1)
        outline = np.asarray(bat_polygon(f), np.float64)
        c, s = math.cos(a), math.sin(a)
        pts = np.column_stack(
            [
                f.pivot[0] + c * outline[:, 0] - s * outline[:, 1],
                f.pivot[1] + s * outline[:, 0] + c * outline[:, 1],
            ]
        )
        box = self.lens.box(np.column_stack([pts, np.zeros(len(pts))]), pad=3)
        sprite = None
        if box is not None:
            r0, r1, c0, c1 = box
            sd = _sd_convex(
                self.lens.x[r0:r1, c0:c1].astype(np.float64),
                self.lens.y[r0:r1, c0:c1].astype(np.float64),
                pts,
            )
            pix = self._m_per_px()
            alpha = np.clip(0.5 - sd / pix, 0, 1).astype(np.float32)
            body = np.clip(0.5 - (sd + 0.003) / pix, 0, 1)[..., None]
            rubber = np.array([40, 40, 190], np.float32)  # red rubber ring
            plastic = np.array([228, 230, 232], np.float32)  # white bat
            colour = rubber + (plastic - rubber) * body
            sprite = _Sprite(box, colour.astype(np.float32), alpha[..., None])
        self._flipper_cache[key] = sprite
        return sprite

    # --- frames --------------------------------------------------------------------------
    def capture(self, game) -> Frame:
        """The frame of ``game``'s current state, taken as the exposure midpoint.

        ``t_ns`` is the exposure start on the camera clock (simulation time plus
        ``clock_offset_s``); the counter goes up by one per call.
        """
        p = self.params
        t = float(game.now)
        # A new game, or the same one reset (a new event list): start from scratch.
        if self._game_id != id(game) or self._events is not game.events:
            self._game_id, self._events, self._events_seen = id(game), game.events, 0
            self._last_v, self._shake, self._until = None, None, {}
        new_events = game.events[self._events_seen :]
        self._events_seen = len(game.events)
        in_play = bool(game.ball_in_play)
        x, y, vx, vy = game.ball_state() if in_play else (math.nan,) * 4
        impact = 0.0
        for e in new_events:
            if e.kind == ev.KICK:
                impact = max(impact, abs(e.value))
                if e.element in self._parts:
                    self._until[e.element] = e.t + p.moving_part_s
            elif e.kind == ev.TARGET_HIT and e.element in self._parts:
                self._until[e.element] = e.t + p.moving_part_s
            if e.kind in (ev.KICK, ev.TARGET_HIT) and (self._near_lamps or self._flashers):
                # Inserts and a flasher follow the game: lit from the hit on for a while.
                gl = p.realism.game_lights
                for key in self._near_lamps.get(e.element, ()):
                    self._until[key] = e.t + gl.insert_hold_s
                if f"flash:{e.element}" in self._flashers:
                    self._until[f"flash:{e.element}"] = e.t + gl.flasher_s
        if in_play:
            if self._last_v is not None and 0 < t - self._last_v[0] <= 0.1:
                impact = max(impact, math.hypot(vx - self._last_v[1], vy - self._last_v[2]))
            self._last_v = (t, vx, vy)
        else:
            self._last_v = None
        if impact >= p.shake_impact_mps and p.shake_px > 0:
            amp = min(p.shake_px, max(1.0, p.shake_px * impact / (2 * p.shake_impact_mps)))
            a = self._noise_rng.uniform(0, 2 * math.pi)
            self._shake = (t, amp, np.array([math.cos(a), math.sin(a)]))
        shake = self._shake_at(t)
        flippers = {s: float(game.flipper_angle(s)) for s in SIDES}
        ball = (x, y, vx, vy) if in_play else None
        # In name order: displaced parts are drawn over each other, and a set's order
        # changes with the process's string hashing (PYTHONHASHSEED): other bytes each run.
        active = sorted(n for n, until in self._until.items() if t <= until)
        image, uv = self._compose(t + p.clock_offset_s, flippers, ball, shake, active)
        visible = uv is not None and 0 <= uv[0] < p.width and 0 <= uv[1] < p.height
        truth = FrameTruth(
            ball_visible=bool(in_play and visible),
            ball_xy=(x, y) if in_play else None,
            ball_uv=uv if in_play and visible else None,
            ball_velocity=(vx, vy) if in_play else None,
            flippers_up={s: bool(game.flipper_up(s)) for s in SIDES},
            flipper_angles=flippers,
        )
        frame = Frame(image, self._t_ns(t), self.counter, truth)
        self.counter += 1
        return frame

    def empty_frames(
        self,
        n: int,
        seed: int | None = None,
        period_s: float | None = None,
        start_s: float | None = None,
    ) -> list[Frame]:
        """``n`` frames of the table without a ball, flippers down, lamps blinking and GI
        drifting, ``period_s`` apart (default: one frame period) from simulation time
        ``start_s`` (default: drawn from ``seed``): the input of the background models."""
        if n < 0:
            raise ValueError(f"n = {n}: ask for zero or more frames")
        if period_s is not None and not period_s > 0:
            raise ValueError(f"period_s = {period_s}: give a time > 0 between frames")
        rng = np.random.default_rng(self.seed if seed is None else seed)
        noise_seed = int(rng.integers(2**63))
        start = float(rng.uniform(0, 60))
        if start_s is not None:
            start = float(start_s)
        rest = self._rest_angles()
        frames = []
        with self.noise_stream(noise_seed):
            for k in range(n):
                t = start + (k / self.params.fps if period_s is None else k * float(period_s))
                image, _ = self._compose(t + self.params.clock_offset_s, rest, None, (0, 0), set())
                truth = FrameTruth(False, None, None, None, dict.fromkeys(SIDES, False), dict(rest))
                frames.append(Frame(image, self._t_ns(t), k, truth))
        return frames

    @contextmanager
    def noise_stream(self, seed: int):
        """Frames rendered in this context draw their noise from ``seed``'s stream; the
        camera's own stream resumes after, as if they had not been taken (a calibration's
        views then leave the sequence after them as it was)."""
        saved = self._noise_rng
        self._noise_rng = np.random.default_rng(seed)
        finish = self._finish
        codec = finish.codec if finish is not None else None
        if codec is not None:  # a clip of its own: the camera's video stream is left alone
            finish.new_sequence()
        try:
            yield
        finally:
            self._noise_rng = saved
            if codec is not None:
                finish.codec = codec

    def ball_frame(self, ball: tuple[float, float, float, float], t: float) -> Frame:
        """The frame at simulation time ``t`` of the table with the flippers at rest and a
        ball at ``ball`` = (x, y, vx, vy) (m, m/s: the velocity blurs it), unshaken: a view
        with exact truth for measuring the tracker at chosen places. Lamps, GI and noise are
        those of time ``t``; the counter and the shake state are left alone."""
        rest = self._rest_angles()
        x, y, vx, vy = (float(c) for c in ball)
        p = self.params
        finish = self._finish
        codec = finish.codec if finish is not None else None
        if codec is not None:  # a still: a key frame of its own, the video stream left alone
            finish.new_sequence()
        image, uv = self._compose(t + p.clock_offset_s, rest, (x, y, vx, vy), (0, 0), set())
        if codec is not None:
            finish.codec = codec
        visible = 0 <= uv[0] < p.width and 0 <= uv[1] < p.height
        truth = FrameTruth(
            ball_visible=visible,
            ball_xy=(x, y),
            ball_uv=uv if visible else None,
            ball_velocity=(vx, vy),
            flippers_up=dict.fromkeys(SIDES, False),
            flipper_angles=rest,
        )
        return Frame(image, self._t_ns(t), 0, truth)

    def _rest_angles(self) -> dict[str, float]:
        return {s: math.radians(self.pf.flippers[s].rest_deg) for s in SIDES}

    def _t_ns(self, t: float) -> int:
        p = self.params
        return int(round((t + p.clock_offset_s) * 1e9)) - int(round(p.exposure_s * 0.5e9))

    def _shake_at(self, t: float) -> tuple[int, int]:
        if self._shake is None:
            return (0, 0)
        t0, amp, direction = self._shake
        dt = t - t0
        if dt > 6 * self.params.shake_decay_s:
            self._shake = None
            return (0, 0)
        s = (
            amp
            * math.exp(-dt / self.params.shake_decay_s)
            * math.cos(2 * math.pi * self.params.shake_hz * dt)
        )
        return (int(round(s * direction[0])), int(round(s * direction[1])))

    def _compose(
        self, t_cam, flippers, ball, shake, active
    ) -> tuple[np.ndarray, tuple[float, float] | None]:
        p, m = self.params, self.margin
        dx, dy = shake
        h, w = p.height, p.width
        gi = self.gi_colour(t_cam)
        out = np.empty((h, w, 3), np.uint8)
        # GI and shake in one pass: a diagonal colour transform of a shifted canvas window.
        cv2.transform(self.base[m - dy : m - dy + h, m - dx : m - dx + w], np.diag(gi), dst=out)
        ox, oy = dx - m, dy - m  # canvas -> frame offset
        gim = np.diag(gi)
        for name in active:
            s = self._parts.get(name)
            if s is not None:
                dst, src = self._clip(s, ox, oy)
                if dst is not None:
                    out[dst] = cv2.transform(s.data[src], gim)
        lit = self.lamps_lit(t_cam)
        for name in active:
            i = self._cap_lamp.get(name)
            if i is not None:
                lit[i] = True
            elif self._near_lamps:
                i = self._insert_key.get(name)
                if i is not None:
                    lit[i] = True
        for i in np.flatnonzero(lit):
            s = self._lamp_sprites[i]
            if s is not None:
                dst, src = self._clip(s, ox, oy)
                if dst is not None:
                    cv2.add(out[dst], s.data[src], dst=out[dst])
        if self._flashers:
            for name in active:
                s = self._flashers.get(name)
                if s is not None:
                    dst, src = self._clip(s, ox, oy)
                    if dst is not None:
                        cv2.add(out[dst], cv2.transform(s.data[src], gim), dst=out[dst])
        for side in SIDES:
            s = self._flipper_sprite(side, flippers[side])
            if s is not None:
                dst, src = self._clip(s, ox, oy)
                if dst is not None:
                    region = out[dst].astype(np.float32)
                    a = s.alpha[src]
                    region += (s.data[src] * gi.astype(np.float32) - region) * a
                    out[dst] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
        uv = None
        real = p.realism
        if ball is not None:
            if real.shutter.row_time_s > 0:
                ball = self._rolled(ball, oy + m)
            uv = self._draw_ball(out, ball, gi, ox, oy)
        if real.hands.period_s > 0:
            self._draw_hands(out, t_cam, gi, ox + m, oy + m)
        if self._finish is not None:
            out = self._finish.scene(out, t_cam)
        if self._noise is not None:
            pos, neg, slack = self._noise
            a, b = self._noise_rng.integers(0, slack, 2)
            cv2.add(out, pos[a : a + h, b : b + w], dst=out)
            cv2.subtract(out, neg[a : a + h, b : b + w], dst=out)
        if self._finish is not None:
            out = self._finish.sensor(out, self._noise_rng)
        return out, uv

    def _draw_hands(self, out, t_cam: float, gi, dx: int, dy: int) -> None:
        """The player's hands over the cabinet's front corners (shaken with the image)."""
        hp = self.params.realism.hands
        tb = self.pf.table
        todo, cloth = [], []
        for side, corner, inward in ((0, (tb.x_min, tb.y_min), (0.6, 0.8)),
                                     (1, (tb.x_max, tb.y_min), (-0.6, 0.8))):  # fmt: skip
            k = rl.hand_progress(hp, t_cam, self._hand_phase[side])
            if k <= 0:
                continue
            polys = rl.hand_outlines(corner, inward, k, hp)
            # Above the playfield: hands rest on the lockdown bar and the side rails.
            px = [self.model.project(np.column_stack([q, np.full(len(q), 0.05)])) + (dx, dy)
                  for q in polys]  # fmt: skip
            todo.append(px)
            cloth.append(self._sleeves[side])
        if todo:
            rl.draw_hands(out, todo, cloth, gi)

    def _rolled(self, ball, shake_dy: float):
        """The ball where it is when its rows are exposed under the rolling shutter: row v
        is exposed (v - middle row) x row time after the frame's middle row, and the ball
        moves meanwhile (at its velocity now; the shear across its own rows is left out)."""
        x, y, vx, vy = ball
        r, e = self.pf.ball.radius, 1e-3
        q = self.model.project(np.array([[x, y, r], [x + vx * e, y + vy * e, r]]))
        v_px = (q[1, 1] - q[0, 1]) / e  # rows per second
        rt = self.params.realism.shutter.row_time_s
        row = q[0, 1] + shake_dy - (self.params.height - 1) / 2
        # The ball's rows move too: solve row(dt) = row + v_px dt for dt = row(dt) x rt.
        dt = row * rt / (1.0 - v_px * rt)
        return (x + vx * dt, y + vy * dt, vx, vy)

    def _clip(self, s: _Sprite, ox: int, oy: int):
        """Frame slice and sprite slice of sprite ``s`` shifted by (ox, oy), clipped."""
        h, w = self.params.height, self.params.width
        r0, r1, c0, c1 = s.r0 + oy, s.r1 + oy, s.c0 + ox, s.c1 + ox
        a0, a1, b0, b1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
        if a0 >= a1 or b0 >= b1:
            return None, None
        return (slice(a0, a1), slice(b0, b1)), (slice(a0 - r0, a1 - r0), slice(b0 - c0, b1 - c0))

    # --- the ball -------------------------------------------------------------------------
    def _draw_ball(self, out, ball, gi, ox, oy) -> tuple[float, float]:
        """Shadow and chrome ball into ``out``; returns the true (shaken) pixel centre."""
        p, lens = self.params, self.lens
        x, y, vx, vy = ball
        r = self.pf.ball.radius
        centre = np.array([x, y, r])
        # The centre and the local pixel Jacobian at the ball (plane z = r), for the blur and
        # the reflections, from one projection of three points.
        e = 1e-3
        q = self.model.project(np.array([[x, y, r], [x + e, y, r], [x, y + e, r]]))
        shift = np.array([ox + self.margin, oy + self.margin], np.float64)  # the shake
        uv = q[0] + shift  # frame pixels, shake included
        uv_c = uv - (ox, oy)  # canvas pixels
        jac = np.column_stack([(q[1] - q[0]) / e, (q[2] - q[0]) / e])  # px per m
        blur = jac @ np.array([vx, vy]) * p.exposure_s if p.motion_blur else np.zeros(2)
        cam_c = lens.r @ centre + lens.t
        self._draw_shadow(out, centre, ox, oy)
        half = 1.15 * lens.f * r / cam_c[2] + 3 + 0.5 * float(np.abs(blur).max()) + 2
        r0 = max(0, int(uv_c[1] - half))
        r1 = min(lens.shape[0], int(uv_c[1] + half) + 2)
        c0 = max(0, int(uv_c[0] - half))
        c1 = min(lens.shape[1], int(uv_c[0] + half) + 2)
        if r0 >= r1 or c0 >= c1:
            return (float(uv[0]), float(uv[1]))
        # Ray-sphere intersection per pixel, in the camera frame: exact silhouette and normals.
        xn = lens.xn[r0:r1, c0:c1].astype(np.float64)
        yn = lens.yn[r0:r1, c0:c1].astype(np.float64)
        inv = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
        b = (xn * cam_c[0] + yn * cam_c[1] + cam_c[2]) * inv  # ray . centre
        perp2 = np.maximum(cam_c @ cam_c - b * b, 0.0)  # squared ray-centre distance
        pix_m = cam_c[2] / lens.f
        alpha = np.clip(0.5 - (np.sqrt(perp2) - r) / pix_m, 0.0, 1.0)
        sel = alpha > 0  # shade only the ball's own pixels, one 1-D array per component
        inv_s = inv[sel]
        dx, dy, dz = xn[sel] * inv_s, yn[sel] * inv_s, inv_s
        s = b[sel] - np.sqrt(r * r - np.minimum(perp2[sel], r * r * 0.9999))
        nx, ny, nz = ((s * dc - cc) / r for dc, cc in zip((dx, dy, dz), cam_c, strict=True))
        dn2 = 2 * (dx * nx + dy * ny + dz * nz)
        rx, ry, rz = dx - dn2 * nx, dy - dn2 * ny, dz - dn2 * nz
        rot = lens.r  # camera -> playfield: v_pf[j] = sum_i v_cam[i] rot[i, j]
        refl_pf = [rx * rot[0, j] + ry * rot[1, j] + rz * rot[2, j] for j in range(3)]
        normal_pf = [nx * rot[0, j] + ny * rot[1, j] + nz * rot[2, j] for j in range(3)]
        mirror = p.realism.mirror
        if mirror.enabled:
            colour = self._mirrored(out, refl_pf, normal_pf, centre, gi, shift)
            colour *= mirror.reflectance
        else:
            colour = self._environment(out, refl_pf, normal_pf, centre, gi, shift)
            colour *= p.ball_reflectivity
        # Highlights: the lights mirrored in the chrome.
        for light in self.lights:
            ld = np.asarray(light.xyz) - centre
            ld /= np.linalg.norm(ld)
            cos = refl_pf[0] * ld[0] + refl_pf[1] * ld[1] + refl_pf[2] * ld[2]
            spec = np.clip(cos, 0, 1) ** 400
            if mirror.enabled:
                spec *= mirror.highlight_gain
            colour += (255 * light.intensity * spec)[:, None]
        a_sel = alpha[sel]
        premult = np.zeros(alpha.shape + (3,), np.float32)
        premult[sel] = np.clip(colour, 0, 255) * a_sel[:, None]
        a = alpha.astype(np.float32)
        if p.motion_blur and float(np.hypot(*blur)) > 0.3:
            kernel = _line_kernel(blur)
            premult = cv2.filter2D(premult, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            a = cv2.filter2D(a, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        sprite = _Sprite((r0, r1, c0, c1), premult, a[..., None])
        dst, src = self._clip(sprite, ox, oy)
        if dst is not None:
            region = out[dst].astype(np.float32)
            region = region * (1 - sprite.alpha[src]) + sprite.data[src]
            out[dst] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
        return (float(uv[0]), float(uv[1]))

    def _environment(self, out, refl, normal, centre, gi, shift):
        """Colour (N, 3) the chrome reflects along rays ``refl`` (x, y, z component arrays,
        playfield frame) leaving the ball's surface at ``normal``."""
        h, w = self.params.height, self.params.width
        r = self.pf.ball.radius
        rx, ry, rz = refl
        # Downward rays meet the playfield: sample the frame where the camera sees the hit
        # point (the frame already holds the lamps, the flippers and the ball's own
        # shadow). At the rim a grazing ray meets the floor point that pixel shows without
        # the ball, so the rim reads as the table there, as on a real chrome ball.
        sz = centre[2] + r * normal[2]
        reach = np.minimum(np.where(rz < -0.05, sz / np.maximum(-rz, 0.05), 0.12), 0.12)
        hit = np.column_stack([centre[j] + r * normal[j] + refl[j] * reach for j in range(3)])
        px = self.model.project(hit) + shift
        ui = np.clip(np.rint(px[:, 0]).astype(np.int32), 0, w - 1)
        vi = np.clip(np.rint(px[:, 1]).astype(np.int32), 0, h - 1)
        floor = out[vi, ui].astype(np.float64)
        # Upward rays see the cabinet and the lit room above: tinted by the GI.
        sky = (150 + 90 * np.clip(rz, 0, 1))[:, None] * (gi * np.array([1.0, 1.0, 1.05]))
        k = np.clip((rz + 0.1) / 0.4, 0, 1)[:, None]
        return floor * (1 - k) + sky * k

    def _mirrored(self, out, refl, normal, centre, gi, shift):
        """Colour (N, 3) the chrome mirrors along rays ``refl`` (playfield frame) from its
        surface at ``normal``, under ``camera.realism.mirror``: downward rays meet the
        playfield (sampled from the frame drawn so far: the print, lit lamps and flashers,
        the ball's shadow); upward rays meet the glass, which mirrors the playfield by
        Schlick's Fresnel term and shows the room through it."""
        m = self.params.realism.mirror
        h, w = self.params.height, self.params.width
        r = self.pf.ball.radius
        rx, ry, rz = refl
        sx, sy, sz = (centre[j] + r * normal[j] for j in range(3))
        down = rz < 0
        # Ray length to the playfield: straight down, or up to the glass and back down.
        t = np.where(
            down, sz / np.maximum(-rz, 1e-6), (2 * m.glass_height_m - sz) / np.maximum(rz, 1e-6)
        )
        along = t * np.sqrt(rx * rx + ry * ry)
        t = t * np.minimum(1.0, m.max_reach_m / np.maximum(along, 1e-9))
        hit = np.column_stack([sx + rx * t, sy + ry * t, np.zeros_like(t)])
        px = self.model.project(hit) + shift
        ui = np.clip(np.rint(px[:, 0]).astype(np.int32), 0, w - 1)
        vi = np.clip(np.rint(px[:, 1]).astype(np.int32), 0, h - 1)
        floor = out[vi, ui].astype(np.float64)
        cos_i = np.clip(rz, 0.0, 1.0)
        fresnel = np.where(down, 1.0, m.glass_r0 + (1 - m.glass_r0) * (1 - cos_i) ** 5)[:, None]
        # Beyond the glass: the cabinet's insides low down, the room above them.
        cu, cv = (self.model.project(centre[None]) + shift)[0] / self._env_scale
        eh, ew = self._env_mean.shape[:2]
        cab = self._env_mean[min(max(int(cv), 0), eh - 1), min(max(int(cu), 0), ew - 1)]
        cab = cab.astype(np.float64) * gi * m.cabinet_gain
        low = (rz < math.sin(math.radians(m.cabinet_elevation_deg)))[:, None]
        beyond = np.where(low, cab, m.room_level * gi)
        return floor * fresnel + beyond * (1 - fresnel)

    def _draw_shadow(self, out, centre, ox, oy) -> None:
        """Darken the playfield where the ball blocks each light (soft-edged).

        Computed on every second pixel and upsampled: the penumbra is several pixels wide.
        """
        p, lens = self.params, self.lens
        if p.shadow_strength <= 0:
            return
        r = self.pf.ball.radius
        pts = [centre * (1, 1, 0)]
        for light in self.lights:
            lpos = np.asarray(light.xyz)
            pts.append(lpos + (centre - lpos) * lpos[2] / (lpos[2] - r))  # shadow centre
        pts = np.array(pts)
        reach = 1.4 * r + 2 * p.shadow_softness_m
        box_pts = np.vstack([pts + (dx, dy, 0) for dx in (-reach, reach) for dy in (-reach, reach)])
        box = lens.box(box_pts, pad=2)
        if box is None:
            return
        r0, r1, c0, c1 = box
        # Relative to the ball: float32 is then ample.
        qx = lens.x[r0:r1:2, c0:c1:2] - np.float32(centre[0])
        qy = lens.y[r0:r1:2, c0:c1:2] - np.float32(centre[1])
        dark = np.zeros(qx.shape, np.float32)
        total = sum(light.intensity for light in self.lights) or 1.0
        bz = np.float32(centre[2])
        for light in self.lights:
            lx = np.float32(light.xyz[0] - centre[0])
            ly = np.float32(light.xyz[1] - centre[1])
            lz = np.float32(light.xyz[2])
            # Distance from the ball centre to the ray from each floor point to the light.
            wx, wy = lx - qx, ly - qy
            cx = -qy * lz - bz * wy
            cy = bz * wx + qx * lz
            cz = -qx * wy + qy * wx
            dist = np.sqrt((cx * cx + cy * cy + cz * cz) / (wx * wx + wy * wy + lz * lz))
            occ = np.clip(0.5 - (dist - np.float32(r)) / np.float32(p.shadow_softness_m), 0, 1)
            dark += np.float32(light.intensity / total) * occ  # each light's share
        keep = 1.0 - np.float32(p.shadow_strength) * dark
        keep = cv2.resize(keep, (c1 - c0, r1 - r0), interpolation=cv2.INTER_LINEAR)
        sprite = _Sprite(box, keep[..., None])
        dst, src = self._clip(sprite, ox, oy)
        if dst is not None:
            region = out[dst].astype(np.float32) * sprite.data[src]
            out[dst] = np.clip(region + 0.5, 0, 255).astype(np.uint8)

    # --- ChArUco views ------------------------------------------------------------------
    def charuco_views(self, spec, count: int, seed: int, distance=(0.38, 0.5)):
        """Views of a ChArUco board at random poses through this camera's lens (views.py)."""
        from pipeline.camera.views import board_views

        return board_views(spec, self.model, count, seed, distance)


def _line_kernel(blur: np.ndarray) -> np.ndarray:
    """Normalised anti-aliased line of length |blur| px, centred: a box blur along it."""
    length = float(np.hypot(*blur))
    size = int(math.ceil(length)) | 1
    size += 2
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2
    n = max(2, int(math.ceil(length * 4)))
    for s in np.linspace(-0.5, 0.5, n):
        px, py = c + s * blur[0], c + s * blur[1]
        # Bilinear splat of each sample: the kernel's centroid is exactly the centre.
        x0, y0 = int(math.floor(px)), int(math.floor(py))
        fx, fy = px - x0, py - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return k / k.sum()


def board_print(spec, px_per_square: int = 200) -> np.ndarray:
    """A printable ChArUco board image (uint8 gray) for ``spec`` (see charuco.board_image)."""
    from pipeline.camera.charuco import board_image

    return board_image(spec, px_per_square)[0]


def bench(frames: int = 120, seed: int = 0) -> dict:
    """ms per 2048x1140 frame (median, p99) on one thread, a ball rolling and flipped."""
    from pipeline.sim.game import PinballGame

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t0 = time.perf_counter()
        cam = SyntheticCamera("default", SyntheticCameraParams(), seed=seed)
        build_s = time.perf_counter() - t0
        game = PinballGame("default", seed=seed)
        game.place_ball((0.18, 0.52), (-0.4, -0.3))
        period = 1.0 / cam.params.fps
        times, cpu = [], []
        for k in range(frames):
            if k % 40 == 20:
                game.press("left")
                game.press("right")
            elif k % 40 == 28:
                game.release("left")
                game.release("right")
            game.advance(period)
            if not game.ball_in_play:
                game.place_ball((0.18, 0.52), (-0.4, -0.3))
            a, c = time.perf_counter(), time.thread_time()
            cam.capture(game)
            times.append(time.perf_counter() - a)
            cpu.append(time.thread_time() - c)
        ms = np.array(times[5:]) * 1e3
        cpu_ms = np.array(cpu[5:]) * 1e3
        return {
            "render_ms_median": float(np.median(ms)),
            "render_ms_p99": float(np.percentile(ms, 99)),
            "frames": len(ms),
            "width": cam.params.width,
            "height": cam.params.height,
            "render_ms_min": float(ms.min()),
            # CPU time of this thread: what a frame costs one core, whatever else runs.
            "render_cpu_ms_median": float(np.median(cpu_ms)),
            "render_cpu_ms_p99": float(np.percentile(cpu_ms, 99)),
            "build_s": build_s,
            "threads": 1,
            # Other processes share the cores: read the figures against the load.
            "load_avg_1min": os.getloadavg()[0],
        }
    finally:
        cv2.setNumThreads(threads)
