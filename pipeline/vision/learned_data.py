"""Training and test frames for the learned ball detector: synthetic only, randomised.

A *session* is one synthetic camera whose settings are drawn at random (domain
randomisation: exposure, noise, the chrome's reflectivity, GI drift, shake, lamp timing,
the print of the playfield, the render size, the frame rate, the camera's zoom and roll;
most sessions also at the realistic preset with :func:`pipeline.camera.realism.randomised`);
it films a few short *sequences* of the simulator: a ball placed anywhere on the lower
playfield with a random velocity, dropped onto a ramp, or resting in a raised flipper's
cradle, flippers flipping at random, and now and then a table without a ball. Every frame
keeps the camera's exact truth (``Frame.truth.ball_uv``, the true pixel centre). No real
frame is used anywhere.

Training sessions and held-out sessions come from disjoint seed streams and disjoint
playfield prints (even ``art_seed`` for training, odd for held-out), so a held-out score is
a score on a table the network has not seen painted.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.camera import realism
from pipeline.camera.frame import Frame
from pipeline.camera.overhead import lower_playfield_box
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.playfield import Playfield
from pipeline.sim.game import SIDES, PinballGame
from pipeline.vision.learned import downscale, full_to_input

Range = tuple[float, float]


class RandomiseSettings(BaseModel):
    """What a session's camera draws (params.yaml ``learned_tracker.randomise``): each
    range uniform (``exposure_s`` log-uniform) unless said otherwise."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # Render sizes (W, H), one drawn per session: 480 p to the loop's 2048 x 1140.
    sizes: list[tuple[int, int]] = Field(
        default=[(854, 480), (1024, 570), (1280, 720), (2048, 1140)], min_length=1
    )
    # ...drawn with these weights (None: equal): a realistic 2048 x 1140 frame costs ~90 ms
    # to render and its camera ~3 s to build, five times a 1024 x 570 one.
    size_weights: list[float] | None = [3.0, 3.0, 2.0, 1.0]
    fps: list[float] = Field(default=[30.0, 50.0, 60.0], min_length=1)
    exposure_s: Range = (0.0005, 1.0 / 60)  # capped at 0.9 of the frame period
    noise_sigma: Range = (0.0, 6.0)  # grey levels
    ball_reflectivity: Range = (0.55, 1.0)
    gi_amplitude: Range = (0.0, 0.3)
    shake_px: Range = (0.0, 4.0)
    lamp_period_s: Range = (0.1, 2.0)  # the low end of a session's range; high = 1.5-4x it
    lamp_duty: Range = (0.2, 0.8)
    glare_strength: Range = (0.0, 120.0)
    shadow_strength: Range = (0.2, 0.8)
    in_per_px: Range = (0.016, 0.024)  # zoom: playfield inches per pixel at 2048 wide
    roll_deg: Range = (-4.0, 4.0)
    ball_speed_mps: Range = (0.0, 4.0)  # a placed ball's speed
    flip_rate: float = Field(0.08, ge=0, le=1)  # per frame and flipper: toggled
    # Share of the sessions drawn at the realistic preset and its own randomiser
    # (pipeline.camera.realism: mirror ball, sensor noise, rolling shutter, JPEG / H.264,
    # white balance, mains flicker, game lights, hands, busier art) on top of the draws here.
    realistic_share: float = Field(0.7, ge=0, le=1)
    # Shares of the sequences: a ball placed / dropped on a ramp / cradled / no ball.
    scenarios: tuple[float, float, float, float] = (0.6, 0.15, 0.1, 0.15)

    @model_validator(mode="after")
    def _check(self) -> RandomiseSettings:
        for name in type(self).model_fields:
            value = getattr(self, name)
            is_range = isinstance(value, tuple) and len(value) == 2
            if is_range and not value[0] <= value[1]:
                raise ValueError(f"{name} {list(value)}: give (low, high) with low <= high")
        if self.size_weights is not None and len(self.size_weights) != len(self.sizes):
            raise ValueError(
                f"size_weights has {len(self.size_weights)} entries for {len(self.sizes)} "
                "sizes: give one weight per size (or none)"
            )
        if self.size_weights is not None and (
            min(self.size_weights) < 0 or sum(self.size_weights) <= 0
        ):
            raise ValueError("size_weights: weights >= 0 with a positive sum")
        if min(self.scenarios) < 0 or sum(self.scenarios) <= 0:
            raise ValueError("scenarios: four shares >= 0 (placed, dropped, cradled, empty)")
        if not (0 < self.exposure_s[0] and self.exposure_s[1] <= 1):
            raise ValueError("exposure_s: (low, high) with 0 < low, high <= 1 s")
        return self


def random_camera(
    base: SyntheticCameraParams, r: RandomiseSettings, rng: np.random.Generator, art_parity: int
) -> SyntheticCameraParams:
    """``base`` with every randomised setting drawn from ``r``; ``art_parity`` 0 or 1 picks
    even or odd playfield prints (training or held-out)."""
    weights = np.asarray(r.size_weights or [1.0] * len(r.sizes), float)
    w, h = r.sizes[int(rng.choice(len(r.sizes), p=weights / weights.sum()))]
    fps = float(rng.choice(r.fps))
    lo, hi = r.exposure_s
    hi = min(hi, 0.9 / fps)
    exposure = math.exp(rng.uniform(math.log(min(lo, hi)), math.log(hi)))
    period_lo = rng.uniform(*r.lamp_period_s)
    duty = sorted(rng.uniform(*r.lamp_duty, 2))
    overhead = base.overhead.model_copy(
        update={
            "in_per_px": float(rng.uniform(*r.in_per_px)),
            "roll_deg": float(rng.uniform(*r.roll_deg)),
        }
    )
    draws = {
        "width": int(w),
        "height": int(h),
        "fps": fps,
        "exposure_s": exposure,
        "noise_sigma": float(rng.uniform(*r.noise_sigma)),
        "ball_reflectivity": float(rng.uniform(*r.ball_reflectivity)),
        "gi_amplitude": float(rng.uniform(*r.gi_amplitude)),
        "shake_px": float(rng.uniform(*r.shake_px)),
        "lamp_period_s": (period_lo, period_lo * float(rng.uniform(1.5, 4.0))),
        "lamp_duty": (float(duty[0]), float(duty[1])),
        "glare_strength": float(rng.uniform(*r.glare_strength)),
        "shadow_strength": float(rng.uniform(*r.shadow_strength)),
        "motion_blur": True,
        "art_seed": 2 * int(rng.integers(0, 2**30)) + int(art_parity),
        "overhead": overhead,
    }
    params = SyntheticCameraParams.model_validate({**dict(base), **draws})
    if rng.random() < r.realistic_share:
        params = realism.randomised(params, rng)
        # realism draws a print of its own: keep the training / held-out parity.
        params = params.model_copy(update={"art_seed": draws["art_seed"]})
    return params


def play_sequence(
    camera: SyntheticCamera, rng: np.random.Generator, n_frames: int, r: RandomiseSettings
) -> list[Frame]:
    """``n_frames`` consecutive frames of one scenario drawn from ``r.scenarios``."""
    pf = camera.pf
    camera.reseed(int(rng.integers(2**63)))
    kind = int(rng.choice(4, p=np.asarray(r.scenarios) / sum(r.scenarios)))
    if kind == 3:  # no ball: lamps, GI, noise only, from a random start time
        return camera.empty_frames(n_frames, seed=int(rng.integers(2**63)))
    game = PinballGame(pf, seed=int(rng.integers(2**31)))
    # Start at a random time: the lamps' phases and the GI differ between sequences.
    game.advance(float(rng.uniform(0.0, 5.0)))
    if kind == 0:
        x0, x1, y0, y1 = lower_playfield_box(pf)
        speed, angle = rng.uniform(*r.ball_speed_mps), rng.uniform(0, 2 * math.pi)
        game.place_ball(
            (rng.uniform(x0, x1), rng.uniform(y0, y1)),
            (speed * math.cos(angle), speed * math.sin(angle)),
        )
    elif kind == 1:
        ramp = [k for k in pf.ramps][int(rng.integers(len(pf.ramps)))]
        points = ("upper", "middle", "lower")
        game.drop(f"{ramp}.{points[int(rng.integers(3))]}")
        game.advance(float(rng.uniform(0.0, 0.6)))  # somewhere on its way down
    else:
        game.cradle(SIDES[int(rng.integers(2))])
    period = 1.0 / camera.params.fps
    frames = []
    for _ in range(n_frames):
        for side in SIDES:
            if rng.random() < r.flip_rate:
                (game.release if game.flipper_up(side) else game.press)(side)
        game.advance(period)
        frames.append(camera.capture(game))
    return frames


def sessions(
    pf: Playfield,
    base: SyntheticCameraParams,
    r: RandomiseSettings,
    count: int,
    per_camera: int,
    n_frames: int,
    seed: int,
    held_out: bool,
) -> Iterator[tuple]:
    """``count`` sequences as (camera, frames), ``per_camera`` of them through each randomly
    drawn camera; the stream of seed ``seed`` (training or ``held_out``) is reproducible."""
    made = 0
    session = 0
    while made < count:
        rng = np.random.default_rng([seed, int(held_out), session])
        params = random_camera(base, r, rng, art_parity=int(held_out))
        camera = SyntheticCamera(pf, params, seed=int(rng.integers(2**31)))
        for _ in range(min(per_camera, count - made)):
            yield camera, play_sequence(camera, rng, n_frames, r)
            made += 1
        session += 1


@dataclass
class TripletSet:
    """Downscaled sequences and their truth: what the network trains on.

    ``frames`` (S, T, H, W, 3) uint8 at the network's input size; ``uv`` (S, T, 2) the
    true ball centre in input pixels (NaN where the frame has no ball in view). A triplet is
    (s, t) with 1 <= t <= T - 2: frames t - 1, t, t + 1 and the truth of t.
    """

    frames: np.ndarray
    uv: np.ndarray

    @property
    def n_triplets(self) -> int:
        s, t = self.frames.shape[:2]
        return s * (t - 2)

    def triplet(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(3, H, W, 3) frames and the (2,) truth of triplet ``index``."""
        t = self.frames.shape[1] - 2
        s, k = divmod(index, t)
        return self.frames[s, k : k + 3], self.uv[s, k + 1]


def truth_uv(frame: Frame) -> tuple[float, float] | None:
    """The frame's true ball centre in its pixels, or None when no ball is in view."""
    t = frame.truth
    if t is None or not t.ball_visible or t.ball_uv is None:
        return None
    return (float(t.ball_uv[0]), float(t.ball_uv[1]))


def make_triplets(
    pf: Playfield,
    base: SyntheticCameraParams,
    r: RandomiseSettings,
    input_size: tuple[int, int],
    count: int,
    per_camera: int,
    n_frames: int,
    seed: int,
    held_out: bool = False,
    progress: bool = False,
) -> TripletSet:
    """Render ``count`` randomised sequences of ``n_frames`` and downscale them to
    ``input_size`` (W, H) with their truth (see :class:`TripletSet`)."""
    from tqdm import tqdm

    if n_frames < 3:
        raise ValueError(f"n_frames = {n_frames}: a triplet needs at least 3 frames")
    w, h = input_size
    frames = np.zeros((count, n_frames, h, w, 3), np.uint8)
    uv = np.full((count, n_frames, 2), np.nan, np.float32)
    stream = sessions(pf, base, r, count, per_camera, n_frames, seed, held_out)
    bar = tqdm(stream, total=count, desc="rendering", unit="seq", disable=not progress)
    for i, (camera, seq) in enumerate(bar):
        size = (camera.params.width, camera.params.height)
        for k, f in enumerate(seq):
            frames[i, k] = downscale(f.image, input_size)
            c = truth_uv(f)
            if c is not None:
                uv[i, k] = full_to_input(c, size, input_size)
    return TripletSet(frames, uv)
