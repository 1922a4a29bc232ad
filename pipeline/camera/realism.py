"""Camera realism: what a real overhead camera adds to the rendered scene (issue 26).

Real footage of a pinball machine differs from a clean render in ways that break a tracker
tuned on renders: the chrome ball mirrors the table, so only part of its disc differs from the
background; a phone's exposure (up to 1/60 s) draws a moving ball as a streak; the sensor's
noise grows with the signal; a rolling shutter exposes the rows one after another; the GI
lamps flicker at twice the mains frequency; inserts and flashers light with the game; the
white balance is off under incandescent light; the frames are JPEG or H.264 compressed; the
player's hands and sleeves reach into the bottom corners. Each effect is a knob here with a
physical unit, all off by default (today's frames, byte for byte), all on in the
``realistic`` preset (:data:`REALISTIC`) and drawn per session by :func:`randomised`
(domain randomisation) for the tracking stage and for training a learned detector.

This module holds the knobs (:class:`RealismParams`, params.yaml ``camera.realism``) and the
whole-frame effects (:class:`Finish`: flicker, sensor noise, white balance, compression;
:func:`draw_hands`). The effects that need the scene (the mirror ball, rolling shutter,
inserts and flashers, busier art) are drawn by :mod:`pipeline.camera.synthetic` and
:mod:`pipeline.camera.art` from the same knobs.

In params.yaml, section ``camera:``::

    preset: none          # every effect off: the frames of the renderer before issue 26
    preset: realistic     # REALISTIC laid under the section's own keys, e.g. with
    realism:              # ...single knobs of the preset overridden:
      compression: {jpeg_quality: 90}

What the section sets wins over the preset; ``exposure_s`` of the preset is capped at the
frame period of ``loop.camera_hz``. The realistic frames are self-consistent, not calibrated
against real footage: ``rig track-eval`` on real labelled frames decides.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.camera.synthetic import SyntheticCameraParams

_FROZEN = ConfigDict(extra="forbid", frozen=True)


class MirrorParams(BaseModel):
    """The chrome ball as a mirror: each pixel shows what its reflected ray meets.

    Downward rays meet the playfield (art, lit lamps, flashers, the ball's own shadow: they
    are sampled from the frame drawn so far). Upward rays meet the playfield glass, which
    mirrors the playfield again by Fresnel's law (Schlick's approximation from
    ``glass_r0``, more towards grazing) and lets through what lies beyond: up to
    ``cabinet_elevation_deg`` above the horizon the cabinet's insides (side boards,
    plastics, backbox), printed like the playfield and lit by the same GI, which the mirror
    shows as the print's mean colour around the ball (4 cm scale); higher, the room. On a
    top view a reflected elevation e lands at radius sin(45 deg - e/2) of the disc, so the
    outer part of the disc reads as the table around the ball, and only the middle, which
    mirrors the room, differs from the background (on real footage ~0.45 of the disc).
    """

    model_config = _FROZEN
    enabled: bool = False
    reflectance: float = Field(0.9, ge=0, le=1)  # fraction of the light the chrome returns
    glass_height_m: float = Field(0.09, gt=0)  # height of the playfield glass, m
    glass_r0: float = Field(0.04, ge=0, le=1)  # glass reflectance at normal incidence
    room_level: float = Field(70.0, ge=0, le=255)  # grey level of the room through the glass
    cabinet_elevation_deg: float = Field(30.0, ge=0, le=90)  # cabinet below this elevation
    cabinet_gain: float = Field(1.0, ge=0)  # x the print's mean colour the cabinet shows
    max_reach_m: float = Field(0.3, gt=0)  # a ray meets the playfield no farther than this, m
    highlight_gain: float = Field(1.0, ge=0)  # x the lights' specular highlight (255 at 1)


class SensorParams(BaseModel):
    """The optics' blur, shot noise (Poisson in electrons, so it grows with the signal)
    and read noise."""

    model_config = _FROZEN
    lens_blur_px: float = Field(0.0, ge=0, le=5)  # Gaussian sigma of the lens + demosaic
    # point spread, px; 0: off (a phone at 480p-1080p: ~0.7-1.5 px)
    full_well_e: float = Field(0.0, ge=0)  # electrons that make grey 255 (full well / ISO
    # gain); 0: off. A phone at ISO 400-800 is ~2000-6000 e.
    read_noise_e: float = Field(0.0, ge=0)  # electrons rms per pixel, in the same units


class ShutterParams(BaseModel):
    """A rolling shutter: row k is exposed ``k x row_time_s`` after row 0."""

    model_config = _FROZEN
    row_time_s: float = Field(0.0, ge=0)  # s between successive rows; 0: a global shutter


class CompressionParams(BaseModel):
    """The codec a phone or a recorder stores the frames with (encoded, then decoded)."""

    model_config = _FROZEN
    jpeg_quality: int = Field(0, ge=0, le=100)  # 1-100 (OpenCV's scale); 0: off
    h264_crf: int = Field(-1, ge=-1, le=51)  # x264 constant rate factor; -1: off. Needs
    # PyAV (``pip install av``: its wheels bundle FFmpeg); frames are coded in sequence.


class ColourParams(BaseModel):
    """White balance set for another light than the scene's: a colour cast."""

    model_config = _FROZEN
    light_k: float = Field(0.0, ge=0, le=40000)  # colour temperature of the GI lamps, K; 0: off
    white_balance_k: float = Field(5000.0, ge=1000, le=40000)  # what the camera balances for, K


class FlickerParams(BaseModel):
    """Mains-frequency GI flicker: lamps on AC pulse at twice the mains frequency; the
    exposure integrates the pulse (a rolling shutter turns it into bands)."""

    model_config = _FROZEN
    mains_hz: float = Field(50.0, gt=0)  # 50 (Europe) or 60 (Americas), Hz
    depth: float = Field(0.0, ge=0, le=1)  # peak relative change of the light; 0: off


class GameLightParams(BaseModel):
    """Inserts and flashers that follow the game: a target hit or a kick lights the inserts
    near it and fires a flasher over it."""

    model_config = _FROZEN
    insert_hold_s: float = Field(0.0, ge=0)  # inserts stay lit this long after a hit, s; 0: off
    insert_reach_m: float = Field(0.1, gt=0)  # inserts this close to the hit light, m
    flasher_s: float = Field(0.0, ge=0)  # a flasher burns this long after a hit, s; 0: off
    flasher_gain: float = Field(1.2, ge=0)  # x the GI at the flasher's centre
    flasher_radius_m: float = Field(0.1, gt=0)  # Gaussian radius of its pool of light, m


class HandParams(BaseModel):
    """A hand in a sleeve over each bottom corner of the cabinet, now and then."""

    model_config = _FROZEN
    period_s: float = Field(0.0, ge=0)  # mean time between a hand's visits, s; 0: off
    duty: float = Field(0.3, ge=0, le=1)  # fraction of the period a hand is in view
    reach_m: float = Field(0.18, gt=0)  # how far in from the corner it reaches, m
    width_m: float = Field(0.09, gt=0)  # sleeve width, m
    slide_s: float = Field(0.3, gt=0)  # time to slide in (and out), s


class ArtDetailParams(BaseModel):
    """Busier printed art: more, smaller, higher-contrast print features."""

    model_config = _FROZEN
    features_per_m2: float = Field(0.0, ge=0)  # extra print features per m^2; 0: off
    size_m: tuple[float, float] = (0.004, 0.02)  # their size range, m

    @model_validator(mode="after")
    def _check(self) -> ArtDetailParams:
        if not 0 < self.size_m[0] <= self.size_m[1]:
            raise ValueError("size_m must be (low, high) with 0 < low <= high")
        return self


class RealismParams(BaseModel):
    """params.yaml ``camera.realism``: every effect off by default (see the module doc)."""

    model_config = _FROZEN
    mirror: MirrorParams = MirrorParams()
    sensor: SensorParams = SensorParams()
    shutter: ShutterParams = ShutterParams()
    compression: CompressionParams = CompressionParams()
    colour: ColourParams = ColourParams()
    flicker: FlickerParams = FlickerParams()
    game_lights: GameLightParams = GameLightParams()
    hands: HandParams = HandParams()
    art: ArtDetailParams = ArtDetailParams()

    @property
    def finishes(self) -> bool:
        """Whether any whole-frame effect (:class:`Finish`) is on."""
        return bool(
            self.sensor.full_well_e > 0
            or self.sensor.lens_blur_px > 0
            or self.colour.light_k > 0
            or self.flicker.depth > 0
            or self.compression.jpeg_quality > 0
            or self.compression.h264_crf >= 0
        )


# The realistic preset: a phone over a machine in a lit room (issue 26's real footage).
# Keys of SyntheticCameraParams; ``camera.preset: realistic`` lays it under what params.yaml
# sets. exposure_s is capped at the frame period (see preset_values).
REALISTIC: dict = {
    "exposure_s": 1 / 60,
    "shake_px": 3.0,
    "noise_sigma": 0.0,  # the sensor model below replaces the flat Gaussian
    "realism": {
        "mirror": {"enabled": True},
        "sensor": {"lens_blur_px": 1.0, "full_well_e": 4000.0, "read_noise_e": 6.0},
        "shutter": {"row_time_s": 15e-6},
        "compression": {"jpeg_quality": 75},
        "colour": {"light_k": 3000.0, "white_balance_k": 4200.0},
        "flicker": {"mains_hz": 50.0, "depth": 0.15},
        "game_lights": {"insert_hold_s": 0.5, "flasher_s": 0.12},
        "hands": {"period_s": 8.0},
        "art": {"features_per_m2": 400.0},
    },
}
PRESETS: dict[str, dict] = {"none": {}, "realistic": REALISTIC}
Preset = Literal["none", "realistic"]


def _merge(under: dict, over: dict) -> dict:
    """``over`` laid on ``under``, nested mappings merged key by key."""
    out = dict(under)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def preset_values(raw: dict) -> dict:
    """Raw SyntheticCameraParams fields with ``raw['preset']``'s values laid under them:
    what the params file sets wins, the preset fills the rest."""
    name = raw.get("preset", "none")
    if name not in PRESETS or name == "none":
        return raw  # an unknown name is left for the Literal field to report
    base = dict(PRESETS[name])
    fps = float(raw.get("fps", 50.0))
    # A phone's 1/60 s, but never longer than the frame period of the loop's camera rate.
    base["exposure_s"] = min(base["exposure_s"], 1.0 / fps) if fps > 0 else base["exposure_s"]
    return _merge(base, raw)


def realistic(params: SyntheticCameraParams) -> SyntheticCameraParams:
    """``params`` with the realistic preset (:data:`REALISTIC`) in place of its own values
    for the keys the preset sets (size, rate, lens and seeds stay)."""
    raw = params.model_dump(exclude={"realism", "exposure_s", "shake_px", "noise_sigma"})
    raw["preset"] = "realistic"
    return type(params).model_validate(raw)


# Sizes a randomised session may render at (W, H): 480p to the thesis camera's 2048 x 1140.
SIZES: tuple[tuple[int, int], ...] = ((854, 480), (1024, 570), (1280, 720), (1920, 1080),
                                      (2048, 1140))  # fmt: skip
# What randomised() draws each knob from, per session (documented ranges; log: log-uniform).
RANGES: dict[str, tuple] = {
    "exposure_s": ("log", 1 / 1000, 1 / 60),  # capped at the frame period
    "shake_px": ("uniform", 0.0, 4.0),
    "gi_amplitude": ("uniform", 0.0, 0.2),
    "mirror.reflectance": ("uniform", 0.75, 0.95),
    "mirror.room_level": ("uniform", 20.0, 200.0),
    "mirror.cabinet_elevation_deg": ("uniform", 15.0, 40.0),
    "mirror.cabinet_gain": ("uniform", 0.7, 1.3),
    "mirror.glass_height_m": ("uniform", 0.06, 0.12),
    "mirror.highlight_gain": ("uniform", 0.5, 1.5),
    "sensor.lens_blur_px": ("uniform", 0.5, 1.5),
    "sensor.full_well_e": ("log", 1500.0, 20000.0),
    "sensor.read_noise_e": ("uniform", 2.0, 12.0),
    "shutter.readout_s": ("uniform", 0.0, 0.02),  # whole-frame readout; row time = / height
    "compression.jpeg_quality": ("int", 40, 95),
    "colour.light_k": ("uniform", 2700.0, 4500.0),
    "colour.white_balance_k": ("uniform", 3500.0, 6500.0),
    "flicker.mains_hz": ("choice", 50.0, 60.0),
    "flicker.depth": ("uniform", 0.0, 0.3),
    "game_lights.insert_hold_s": ("uniform", 0.1, 1.0),
    "game_lights.flasher_s": ("uniform", 0.03, 0.2),
    "game_lights.flasher_gain": ("uniform", 0.5, 2.0),
    "hands.period_s": ("uniform", 4.0, 20.0),
    "hands.duty": ("uniform", 0.1, 0.5),
    "art.features_per_m2": ("uniform", 0.0, 800.0),
}


def _draw(rng: np.random.Generator, spec: tuple) -> float:
    kind, lo, hi = spec
    if kind == "log":
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if kind == "int":
        return int(rng.integers(lo, hi + 1))
    if kind == "choice":
        return float((lo, hi)[int(rng.integers(2))])
    return float(rng.uniform(lo, hi))


def randomised(
    params: SyntheticCameraParams, rng: np.random.Generator, vary_size: bool = False
) -> SyntheticCameraParams:
    """The realistic preset of ``params`` with every knob drawn from :data:`RANGES` (and a
    new print, ``art_seed``), one draw per session: domain randomisation, seeded by ``rng``.
    ``vary_size`` also draws the resolution from :data:`SIZES`."""
    raw = realistic(params).model_dump()
    if vary_size:
        raw["width"], raw["height"] = SIZES[int(rng.integers(len(SIZES)))]
    for key, spec in RANGES.items():
        value = _draw(rng, spec)
        if key == "exposure_s":
            value = min(value, 1.0 / raw["fps"])
        if key == "shutter.readout_s":
            key, value = "shutter.row_time_s", value / raw["height"]
        *path, leaf = key.split(".")
        node = raw if not path else raw["realism"][path[0]]
        node[leaf] = value
    raw["art_seed"] = int(rng.integers(2**31))
    return type(params).model_validate(raw)


# --- whole-frame effects ------------------------------------------------------------------
def blackbody_bgr(kelvin: float) -> np.ndarray:
    """(B, G, R) of a black body at ``kelvin`` (Helland's fit to the CIE data, 1000-40000 K),
    0-255."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    if t <= 66:
        g = 99.4708025861 * math.log(t) - 161.1195681661
    else:
        g = 288.1221695283 * (t - 60) ** -0.0755148492
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10) - 305.0447927307
    return np.clip(np.array([b, g, r]), 1.0, 255.0)


def white_balance_gains(p: ColourParams) -> np.ndarray:
    """Per-channel (B, G, R) gains of a scene lit at ``light_k`` seen by a camera balanced for
    ``white_balance_k``, green kept: (1, 1, 1) when they agree."""
    gains = blackbody_bgr(p.light_k) / blackbody_bgr(p.white_balance_k)
    return gains / gains[1]


def flicker_gain(p: FlickerParams, t0: np.ndarray | float, exposure_s: float, phase: float):
    """Relative light collected by an exposure starting at ``t0`` (s, any shape): the mean
    over the exposure of 1 + depth cos(2 pi 2 f t + phase), f the mains frequency."""
    w = 2 * math.pi * 2 * p.mains_hz
    t0 = np.asarray(t0, np.float64)
    if exposure_s * w < 1e-6:
        return 1 + p.depth * np.cos(w * t0 + phase)
    return 1 + p.depth * (np.sin(w * (t0 + exposure_s) + phase) - np.sin(w * t0 + phase)) / (
        w * exposure_s
    )


class _H264:
    """An in-memory x264 encoder and decoder: each frame comes back as a viewer decodes it."""

    def __init__(self, crf: int, width: int, height: int, fps: float):
        try:
            import av
        except ImportError:  # PyAV is optional: only this knob needs it
            raise ValueError(
                "camera.realism.compression.h264_crf needs PyAV: `pip install av` (its wheels "
                "bundle FFmpeg), or set h264_crf: -1 and use jpeg_quality"
            ) from None
        self.av = av
        # yuv420p needs even sizes: pad by one row/column, cut it off after decoding.
        self.w, self.h = width + width % 2, height + height % 2
        self.enc = av.CodecContext.create("libx264", "w")
        self.enc.width, self.enc.height, self.enc.pix_fmt = self.w, self.h, "yuv420p"
        self.enc.time_base = Fraction(1, max(1, round(fps)))
        # zerolatency: no look-ahead and no B-frames, so each frame decodes as it is sent.
        self.enc.options = {"crf": str(crf), "preset": "ultrafast", "tune": "zerolatency",
                            "threads": "1"}  # fmt: skip
        self.dec = av.CodecContext.create("h264", "r")
        self.pts = 0

    def __call__(self, img: np.ndarray) -> np.ndarray:
        h, w = img.shape[:2]
        if (w, h) != (self.w, self.h):
            img = cv2.copyMakeBorder(img, 0, self.h - h, 0, self.w - w, cv2.BORDER_REPLICATE)
        frame = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="bgr24")
        frame.pts = self.pts
        self.pts += 1
        out = None
        for packet in self.enc.encode(frame):
            for d in self.dec.decode(packet):
                out = d.to_ndarray(format="bgr24")
        if out is None:  # pragma: no cover - zerolatency returns every frame at once
            raise RuntimeError("x264 held a frame back: zerolatency should not")
        return np.ascontiguousarray(out[:h, :w])


class Finish:
    """The whole-frame effects, in the order a camera applies them: the light's flicker
    over the exposure (per row under a rolling shutter), the sensor's shot and read noise,
    the white balance, the codec. ``seed`` fixes the flicker's phase; the noise draws from
    the generator passed per frame (the camera's noise stream)."""

    def __init__(self, p: RealismParams, width: int, height: int, fps: float, exposure_s: float,
                 seed: int):  # fmt: skip
        self.p, self.width, self.height, self.fps = p, width, height, fps
        self.exposure_s = exposure_s
        rng = np.random.default_rng([seed, 26])
        self.phase = float(rng.uniform(0, 2 * math.pi))
        # Row k starts its exposure (k - middle) x row time after the frame's middle row.
        rows = np.arange(height, dtype=np.float64) - (height - 1) / 2
        self.row_offset = rows * p.shutter.row_time_s - exposure_s / 2
        self.sigma_lut = None
        s = p.sensor
        if s.full_well_e > 0:
            # Variance in grey levels: signal v grey = v x FW/255 electrons (Poisson), plus
            # the read noise: (v FW/255 + read^2) (255/FW)^2.
            k = 255.0 / s.full_well_e
            v = np.arange(256, dtype=np.float64)
            self.sigma_lut = np.sqrt(v * k + (s.read_noise_e * k) ** 2).astype(np.float32)
            slack = 32
            self.slack = slack
            self.bank = rng.standard_normal((height + slack, width + slack, 3), np.float32)
        self.wb = np.diag(white_balance_gains(p.colour)) if p.colour.light_k > 0 else None
        self.codec = None
        self.new_sequence()

    def new_sequence(self) -> None:
        """Restart the video codec (a new clip: the next frame is a key frame)."""
        c = self.p.compression
        self.codec = (
            _H264(c.h264_crf, self.width, self.height, self.fps) if c.h264_crf >= 0 else None
        )

    def light_gain(self, t_cam: float) -> np.ndarray | float:
        """Relative light per row (H,) at camera time ``t_cam`` (the middle row's exposure
        midpoint), or one number under a global shutter."""
        p = self.p
        if p.flicker.depth <= 0:
            return 1.0
        if p.shutter.row_time_s > 0:
            return flicker_gain(p.flicker, t_cam + self.row_offset, self.exposure_s, self.phase)
        return float(flicker_gain(p.flicker, t_cam - self.exposure_s / 2, self.exposure_s,
                                  self.phase))  # fmt: skip

    def scene(self, img: np.ndarray, t_cam: float) -> np.ndarray:
        """The optics' blur and the light's flicker on the scene (before the sensor)."""
        s = self.p.sensor.lens_blur_px
        if s > 0:
            img = cv2.GaussianBlur(img, (0, 0), s)
        g = self.light_gain(t_cam)
        if np.isscalar(g):
            return img if g == 1.0 else cv2.convertScaleAbs(img, alpha=float(g))
        f = img.astype(np.float32)
        f *= np.asarray(g, np.float32)[:, None, None]
        return np.clip(f + 0.5, 0, 255).astype(np.uint8)

    def sensor(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Shot and read noise, then white balance and the codec."""
        if self.sigma_lut is not None:
            h, w = img.shape[:2]
            a, b = rng.integers(0, self.slack, 2)
            f = self.sigma_lut[img]
            f *= self.bank[a : a + h, b : b + w]
            f += img
            img = np.clip(f + 0.5, 0, 255).astype(np.uint8)
        if self.wb is not None:
            img = cv2.transform(img, self.wb)
        q = self.p.compression.jpeg_quality
        if q > 0:
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(q)])
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if self.codec is not None:
            img = self.codec(img)
        return img


# --- hands ----------------------------------------------------------------------------------
SKIN_BGR = (120, 150, 205)


def hand_progress(p: HandParams, t: float, phase: float) -> float:
    """How far in (0..1) the hand of one corner is at time ``t`` (s): in view for ``duty``
    of each ``period_s``, sliding in and out over ``slide_s``."""
    if p.period_s <= 0 or p.duty <= 0:
        return 0.0
    s = (t + phase) % p.period_s
    stay = p.duty * p.period_s
    if s >= stay:
        return 0.0
    ramp = min(s, stay - s) / p.slide_s
    return float(min(1.0, ramp))


def hand_outlines(corner: tuple[float, float], inward: tuple[float, float], progress: float,
                  p: HandParams) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Sleeve (4, 2) and hand (16, 2) outlines in the playfield plane (m) for the hand at a
    front ``corner`` of the cabinet reaching along ``inward`` (a unit vector), ``progress``
    (0..1) of the way in: what a player's arm at the flipper button covers."""
    d = np.asarray(inward, np.float64)
    n = np.array([-d[1], d[0]])
    c = np.asarray(corner, np.float64)
    half = 0.5 * p.width_m
    tip = c + d * (p.reach_m * progress - half)
    back = c - d * 0.5  # the sleeve runs on out of the picture
    sleeve = np.array([back + n * half, tip + n * half, tip - n * half, back - n * half])
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)[:, None]
    centre = tip + d * 0.6 * half
    hand = centre + 0.8 * half * np.cos(a) * d + 0.65 * half * np.sin(a) * n
    return sleeve, hand


def draw_hands(img: np.ndarray, outlines_px, sleeves, light: np.ndarray) -> np.ndarray:
    """Fill each (sleeve, hand) pixel outline pair of ``outlines_px`` into ``img``: the
    sleeve in its cloth colour of ``sleeves``, the hand in skin, both lit by ``light``
    (B, G, R gains of the GI)."""
    skin = tuple(float(c) for c in np.clip(np.asarray(SKIN_BGR) * light, 0, 255))
    for (sleeve, hand), cloth in zip(outlines_px, sleeves, strict=True):
        colour = tuple(float(c) for c in np.clip(np.asarray(cloth) * light, 0, 255))
        for poly, col in ((sleeve, colour), (hand, skin)):
            cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], col, cv2.LINE_AA, 4)
    return img
