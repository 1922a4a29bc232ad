"""A learned ball detector, the tracker's peer: a small heatmap network over three frames.

The design is TrackNet's (Huang et al. 2019, tennis and badminton balls): three consecutive
colour frames, downscaled and stacked into 9 channels, go through a small encoder-decoder
that outputs one heatmap of the ball centre in the *middle* frame. The ball is where the
heatmap peaks, refined to a sub-pixel position by the centroid of the heatmap around the
peak; a peak below ``threshold`` is a frame without a ball. The frames either side carry the
motion (a ball moves, the printed art and the inserts do not), so no background model is
needed: that is what makes it a peer of the thesis' GMM tracker rather than a variant.

It is trained only on synthetic, randomised frames (:mod:`pipeline.vision.learned_data`,
:mod:`pipeline.vision.learned_train`). A checkpoint carries the network settings it was
trained with and a digest of its weights; :func:`load_detector` rebuilds the network from
them and refuses a file that is not one, was changed, or does not fit its own settings.
"""

from __future__ import annotations

import hashlib
import math
import pickle
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from torch import nn

from pipeline.camera.frame import Frame

#: What a checkpoint of this module says it is (a torch file of anything else is refused).
FORMAT = "pinball-lab learned ball detector"
VERSION = 1


class LearnedModelError(ValueError):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


class NetSettings(BaseModel):
    """The network and how its heatmap is read (params.yaml ``learned_tracker.net``).

    These travel inside the checkpoint: a trained detector is always rebuilt with the
    settings it was trained with.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    # Every frame is downscaled to this size first (W, H); 256 x 144 is 1/8 of the loop's
    # 2048 x 1140, where the ball is ~7 px across.
    input_width: int = Field(256, ge=32, multiple_of=8)
    input_height: int = Field(144, ge=32, multiple_of=8)
    # Channels of the encoder at 1/2, 1/4 and 1/8 of the input size.
    channels: tuple[int, int, int] = (16, 32, 48)
    # The target heatmap: a Gaussian of this sigma (input px) at the true ball centre.
    sigma_px: float = Field(1.5, gt=0.3, le=8)
    # A heatmap peak below this is a frame without a ball.
    threshold: float = Field(0.5, gt=0, lt=1)

    @model_validator(mode="after")
    def _check(self) -> NetSettings:
        if min(self.channels) < 1:
            raise ValueError(f"channels {list(self.channels)}: each must be >= 1")
        return self

    @property
    def input_size(self) -> tuple[int, int]:
        """(W, H) of the network's input."""
        return (self.input_width, self.input_height)

    @property
    def window(self) -> int:
        """Half size of the heatmap window whose centroid is the sub-pixel centre: 3 sigma
        (at 2 sigma the cut-off tails pull a centre half-way between pixels by 0.06 px)."""
        return max(1, math.ceil(3 * self.sigma_px))


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1, k: int = 3) -> nn.Sequential:
    pad = dilation * (k // 2)
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class HeatmapNet(nn.Module):
    """9 channels (three BGR frames) at (H, W) -> one heatmap logit per input pixel.

    Encoder: stride-2 convolutions to 1/2, 1/4 and 1/8 (a dilated layer at 1/8 widens the
    view to tens of input pixels: enough to see where the ball was in the frames either
    side). Decoder: nearest upsampling with skip connections and 1x1 convolutions (cheap
    on one core: a bilinear upsampling of full-size features cost more than the encoder),
    and a last 3x3 convolution at 1/2 whose 4 channels a pixel shuffle turns into the full
    input resolution (sub-pixel convolution, Shi et al. 2016).
    """

    def __init__(self, channels: tuple[int, int, int] = (16, 32, 48)):
        super().__init__()
        c1, c2, c3 = channels
        self.e1 = _block(9, c1, stride=2)
        self.e2 = _block(c1, c2, stride=2)
        self.e3 = _block(c2, c2)
        self.e4 = _block(c2, c3, stride=2)
        self.e5 = _block(c3, c3, dilation=2)
        self.d3 = _block(c3 + c2, c2, k=1)
        self.d2 = _block(c2 + c1, c1, k=1)
        self.head = nn.Conv2d(c1, 4, 3, padding=1)
        # Start every pixel at p ~ 0.02 (the ball is rare): otherwise the first hundreds of
        # steps only learn that (the prior of RetinaNet, Lin et al. 2017).
        nn.init.constant_(self.head.bias, -4.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 9, H, W) in [-0.5, 0.5] -> (N, 1, H, W) logits; H and W multiples of 8."""
        x1 = self.e1(x)
        x2 = self.e3(self.e2(x1))
        x3 = self.e5(self.e4(x2))
        y = self.d3(torch.cat([F.interpolate(x3, size=x2.shape[-2:], mode="nearest"), x2], 1))
        y = self.d2(torch.cat([F.interpolate(y, size=x1.shape[-2:], mode="nearest"), x1], 1))
        return F.pixel_shuffle(self.head(y), 2)


def downscale(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` (H, W, 3) uint8 area-averaged to ``size`` (W, H).

    Halving first (OpenCV's fast 2x2 path) and one area resize last: a direct area resize
    by a non-integer factor costs ~6 ms at 2048 x 1140, this ~1 ms. Averaging (not point
    sampling) keeps the ball's edge where it is within a pixel: the sub-pixel centre needs it.
    """
    w, h = size
    out = image
    while out.shape[1] >= 2 * w and out.shape[0] >= 2 * h:
        out = cv2.resize(out, (out.shape[1] // 2, out.shape[0] // 2), interpolation=cv2.INTER_AREA)
    if out.shape[1] != w or out.shape[0] != h:
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_AREA)
    return out


def to_input(triplets: np.ndarray) -> torch.Tensor:
    """(N, 3, H, W, 3) uint8 frame triplets -> (N, 9, H, W) float network input."""
    n, k, h, w, c = triplets.shape
    x = torch.from_numpy(np.ascontiguousarray(triplets)).permute(0, 1, 4, 2, 3)
    return x.reshape(n, k * c, h, w).float().div_(255.0).sub_(0.5)


def full_to_input(uv, full_size: tuple[int, int], input_size: tuple[int, int]) -> np.ndarray:
    """Pixel centres (..., 2) of a (W, H) frame in the downscaled input's pixels (pixel
    centres at integers in both: an input pixel covers a block of frame pixels)."""
    sx, sy = full_size[0] / input_size[0], full_size[1] / input_size[1]
    uv = np.asarray(uv, np.float64)
    return np.stack([(uv[..., 0] + 0.5) / sx - 0.5, (uv[..., 1] + 0.5) / sy - 0.5], -1)


def input_to_full(uv, full_size: tuple[int, int], input_size: tuple[int, int]) -> np.ndarray:
    """The inverse of :func:`full_to_input`."""
    sx, sy = full_size[0] / input_size[0], full_size[1] / input_size[1]
    uv = np.asarray(uv, np.float64)
    return np.stack([(uv[..., 0] + 0.5) * sx - 0.5, (uv[..., 1] + 0.5) * sy - 0.5], -1)


def gaussian_heatmap(uv, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """The training target: (H, W) float32, exp(-d^2 / 2 sigma^2) around ``uv`` (input px,
    sub-pixel), all zeros when ``uv`` is None or NaN (no ball in the middle frame)."""
    h, w = shape
    out = np.zeros((h, w), np.float32)
    if uv is None or not np.all(np.isfinite(uv)):
        return out
    u, v = float(uv[0]), float(uv[1])
    gx = np.exp(-((np.arange(w, dtype=np.float32) - u) ** 2) / (2 * sigma * sigma))
    gy = np.exp(-((np.arange(h, dtype=np.float32) - v) ** 2) / (2 * sigma * sigma))
    return np.outer(gy, gx).astype(np.float32)


def peak(heat: np.ndarray, window: int) -> tuple[float, tuple[float, float]]:
    """(peak value, sub-pixel (u, v)) of a heatmap (H, W): the centroid of the heatmap in
    the (2 window + 1)^2 square around its maximum."""
    h, w = heat.shape
    i = int(np.argmax(heat))
    r, c = divmod(i, w)
    r0, r1 = max(0, r - window), min(h, r + window + 1)
    c0, c1 = max(0, c - window), min(w, c + window + 1)
    patch = heat[r0:r1, c0:c1].astype(np.float64)
    total = patch.sum()
    if not total > 0:
        return float(heat[r, c]), (float(c), float(r))
    u = (patch.sum(axis=0) * np.arange(c0, c1)).sum() / total
    v = (patch.sum(axis=1) * np.arange(r0, r1)).sum() / total
    return float(heat[r, c]), (float(u), float(v))


def _image_of(x, what: str) -> np.ndarray:
    image = x.image if isinstance(x, Frame) else x
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", type(image).__name__)
        raise ValueError(f"{what} frame: expected an (H, W, 3) BGR image, got {shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"{what} frame: expected uint8 pixels, got {image.dtype}")
    return image


class LearnedDetector:
    """The trained network behind a detector interface: ``detect(prev, cur, next)``.

    Frames are full-resolution BGR images (or :class:`Frame` objects) of any size; the
    answer is in the middle frame's pixels. A stream of frames is downscaled once each:
    the last three downscaled frames are kept (by identity), so ``detect(f1, f2, f3)`` after
    ``detect(f0, f1, f2)`` downscales ``f3`` only. Runs on the CPU in ``torch``'s current
    thread count (the loop and the benchmark use one).
    """

    def __init__(self, net: HeatmapNet, settings: NetSettings, threshold: float | None = None):
        self.net = net.eval()
        self.settings = settings
        self.threshold = settings.threshold if threshold is None else float(threshold)
        self._cache: list[tuple[np.ndarray, np.ndarray]] = []

    def _small(self, image: np.ndarray) -> np.ndarray:
        for ref, small in self._cache:
            if ref is image:
                return small
        small = downscale(image, self.settings.input_size)
        self._cache = [*self._cache[-2:], (image, small)]
        return small

    def heatmap(self, prev, cur, nxt) -> np.ndarray:
        """The ball-centre probability (input H, W) of the middle frame ``cur``."""
        images = [
            _image_of(f, w) for f, w in zip((prev, cur, nxt), ("prev", "cur", "next"), strict=True)
        ]
        if len({im.shape for im in images}) != 1:
            raise ValueError(
                f"frames of different sizes {[im.shape[:2] for im in images]}: "
                "give three consecutive frames of one camera"
            )
        trip = np.stack([self._small(im) for im in images])[None]
        with torch.inference_mode():
            logits = self.net(to_input(trip))
        return torch.sigmoid(logits[0, 0]).numpy()

    def detect(self, prev, cur, nxt) -> tuple[bool, tuple[float, float] | None]:
        """(found, (u, v)): the ball in ``cur`` in its own pixels, from ``prev`` and ``nxt``
        either side of it; (False, None) when the heatmap's peak is below the threshold."""
        found, uv, _ = self.detect_scored(prev, cur, nxt)
        return found, uv

    def detect_scored(self, prev, cur, nxt) -> tuple[bool, tuple[float, float] | None, float]:
        """As :meth:`detect`, with the heatmap's peak value (the detection's confidence)."""
        heat = self.heatmap(prev, cur, nxt)
        value, uv_in = peak(heat, self.settings.window)
        if value < self.threshold:
            return False, None, value
        image = _image_of(cur, "cur")
        u, v = input_to_full(uv_in, (image.shape[1], image.shape[0]), self.settings.input_size)
        return True, (float(u), float(v)), value

    def detect_single(self, frame) -> tuple[bool, tuple[float, float] | None]:
        """One frame on its own (labelled frames that are not consecutive): the frame
        repeated three times. Weaker than a triplet (no motion to go by): the nearest the
        network saw in training is a ball at rest (in a cradle), whose frames differ only
        by noise and lamps; not scored by the stage."""
        return self.detect(frame, frame, frame)


# --- checkpoints -------------------------------------------------------------------------
def weights_digest(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the state dict's names, dtypes, shapes and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def save_detector(path: str | Path, net: HeatmapNet, settings: NetSettings, extra: dict) -> str:
    """Write the trained ``net`` with its ``settings`` and ``extra`` (numbers and strings:
    how it was trained) to ``path``, atomically and read back before it counts
    (:func:`pipeline.rl.checkpoint.save`); returns the file's SHA-256."""
    from pipeline.rl.checkpoint import save

    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    bundle = {
        "format": FORMAT,
        "version": VERSION,
        "settings": settings.model_dump(mode="json"),
        "state_dict": state,
        "weights_sha256": weights_digest(state),
        "extra": extra,
    }
    return save(path, bundle)


def load_detector(path: str | Path, threshold: float | None = None) -> LearnedDetector:
    """The detector saved at ``path`` (no code runs: ``torch.load(weights_only=True)``);
    a :class:`LearnedModelError` naming the file when it is missing or unreadable, not a
    detector checkpoint, changed since it was saved, or its weights do not fit its settings."""
    from pipeline.rl.checkpoint import CheckpointError, load

    path = Path(path)
    try:
        bundle = load(path)
    except CheckpointError as e:
        if isinstance(e.__cause__, pickle.UnpicklingError):
            why = "holds more than weights (loading it would run code): refused"
        else:
            # torch's messages run to many lines: the first names what went wrong.
            why = str(e).removeprefix(f"{path}: ").splitlines()[0].strip()[:160]
        raise LearnedModelError(
            f"{path}: {why}; train it again (python -m stages.learned_tracker)"
        ) from None
    if not isinstance(bundle, dict) or bundle.get("format") != FORMAT:
        raise LearnedModelError(f"{path}: not a learned ball detector checkpoint ({FORMAT!r})")
    if bundle.get("version") != VERSION:
        raise LearnedModelError(
            f"{path}: checkpoint version {bundle.get('version')!r}, this code reads {VERSION}: "
            "train it again"
        )
    try:
        settings = NetSettings.model_validate(bundle.get("settings"))
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "settings"
        raise LearnedModelError(f"{path}: bad network settings ({where}: {first['msg']})") from None
    state = bundle.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise LearnedModelError(f"{path}: no state dict of tensors in the checkpoint")
    if weights_digest(state) != bundle.get("weights_sha256"):
        raise LearnedModelError(
            f"{path}: the weights do not match their SHA-256: the file was changed after "
            "training; train it again"
        )
    net = HeatmapNet(settings.channels)
    want = net.state_dict()
    bad = [
        f"{k} {tuple(state[k].shape)} != {tuple(want[k].shape)}"
        for k in want
        if k in state and state[k].shape != want[k].shape
    ]
    missing, unknown = sorted(set(want) - set(state)), sorted(set(state) - set(want))
    what = (bad and bad[0]) or (missing and f"missing {missing[:2]}")
    what = what or (unknown and f"unknown {unknown[:2]}")
    if what:
        raise LearnedModelError(
            f"{path}: the weights do not fit a network of channels {list(settings.channels)} "
            f"({what}); train it again"
        )
    net.load_state_dict(state)
    return LearnedDetector(net, settings, threshold)


# --- timing ------------------------------------------------------------------------------
def bench(frames: int = 60, sizes=((1024, 570), (2048, 1140)), model: str | None = None) -> dict:
    """ms per frame of the learned detector (median, p99) on one thread, at each frame size
    in ``sizes``, over a stream of rendered frames of a rolling ball: the new frame's
    downscale, the network and the peak. ``model``: a checkpoint to time (default: the
    stage's, when it exists; else an untrained network of the default settings: the time
    does not depend on the weights)."""
    import os

    from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
    from pipeline.sim.game import PinballGame

    default = Path("datasets/learned_tracker/model.pt")
    path = Path(model) if model is not None else (default if default.exists() else None)
    if path is not None:
        detector = load_detector(path)
    else:
        settings = NetSettings()
        torch.manual_seed(0)
        detector = LearnedDetector(HeatmapNet(settings.channels), settings)
    threads, cv_threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    out: dict = {
        "model": str(path) if path is not None else "untrained network, default settings",
        "input_size": list(detector.settings.input_size),
        "channels": list(detector.settings.channels),
        "threads": 1,
        "load_avg_1min": os.getloadavg()[0],
    }
    try:
        for w, h in sizes:
            cam = SyntheticCamera("default", SyntheticCameraParams(width=w, height=h), seed=0)
            game = PinballGame("default", seed=0)
            game.place_ball((0.12, 0.5), (0.3, -1.2))
            images = []
            for _ in range(frames + 2):
                game.advance(1.0 / cam.params.fps)
                if not game.ball_in_play:
                    game.place_ball((0.12, 0.5), (0.3, -1.2))
                images.append(cam.capture(game).image)
            wall, cpu = [], []
            for k in range(1, frames + 1):
                a, c = time.perf_counter(), time.thread_time()
                detector.detect(images[k - 1], images[k], images[k + 1])
                wall.append(time.perf_counter() - a)
                cpu.append(time.thread_time() - c)
            ms, cpu_ms = np.array(wall[3:]) * 1e3, np.array(cpu[3:]) * 1e3
            out[f"{w}x{h}"] = {
                "ms_median": float(np.median(ms)),
                "ms_p99": float(np.percentile(ms, 99)),
                "cpu_ms_median": float(np.median(cpu_ms)),
                "cpu_ms_p99": float(np.percentile(cpu_ms, 99)),
                "frames": int(len(ms)),
            }
    finally:
        torch.set_num_threads(threads)
        cv2.setNumThreads(cv_threads)
    return out
