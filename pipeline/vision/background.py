"""Background models for ball tracking (thesis section 4.2.2, eqs 4.2 and 4.3).

Two models, both built once from N empty-table frames and never updated during a game (as the
thesis does, so that frame processing is never interrupted):

- ``AveragingBackground`` (eq 4.2): the per-pixel mean; a pixel is foreground where any
  channel differs from the mean by more than a threshold.
- ``GMMBackground`` (eq 4.3): the simplified Stauffer-Grimson model. Each pixel and channel is
  an independent mixture of K = 2 Gaussians fitted by EM; the component with the higher
  weight/sigma is the background; a pixel is foreground where any channel lies beyond
  ``k_sigma`` (2.5) sigma of it. Like Stauffer-Grimson and MOG2 (``background_ratio``, 0.9),
  the other component is background too while the first holds under 90% of the weight, so a
  lamp that blinks often is background in both states; ``background_ratio=0`` is the thesis'
  literal one-component rule.

At run time both reduce to an interval [lower, upper] per pixel and channel, stored as uint8,
so the foreground test is one ``cv2.inRange`` (~2.5-3 ms per 2048x1140 frame here), plus a
gathered test of the few lamp values that have a hole ("gap") between their two states. A
search region costs only its own pixels.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from zipfile import BadZipFile

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.io import atomic_write
from pipeline.vision import kernel
from pipeline.vision.steps import Region, clip_region, sample

try:  # OpenCV makes the run-time test ~10x faster; numpy gives the same answer without it.
    import cv2
except ImportError:  # pragma: no cover - cv2 is a project dependency
    cv2 = None

# The floor of a component's sigma, in grey levels: MOG2's (its varMin is 4). Below it EM
# can collapse a component onto one uint8 value, and a lamp's rarer state, fitted to the
# few frames it is in (21 of 100 for one arrow insert here), comes out with a sigma of
# 1.4-1.8 against the sensor's 2, and its 2.5-sigma interval misses that state's noise:
# with the arrow unlit, 600 px of its 100 x 80 window read as foreground at a floor of 1,
# 150 at 2.
MIN_SIGMA = 2.0
EM_ITERATIONS = 12
# Rows per EM work unit: 2 rows of 2048x3 x 100 frames in float32 is ~5 MB, so each EM pass
# runs from cache instead of main memory; and memory stays bounded for a full frame.
CHUNK_ROWS = 2
SPARSE_GAP_FRACTION = 0.25


class FrameError(ValueError):
    """A frame the model cannot use: wrong size, wrong type, empty or corrupt."""


@dataclass(frozen=True)
class Mixture:
    """Per-pixel, per-channel two-component mixture; each array has shape (2, H, W, C)."""

    weight: np.ndarray
    mean: np.ndarray
    sigma: np.ndarray


# --------------------------------------------------------------------------------------------
# Fitting


def _as_stack(frames) -> np.ndarray:
    """Frames as one uint8 array (N, H, W, C), with a clear error for anything else."""
    stack = np.asarray(frames) if not isinstance(frames, list | tuple) else None
    if stack is None:
        if not frames:
            raise FrameError("no frames given to build the background from")
        first = _check_frame(frames[0], None)
        for i, f in enumerate(frames):
            _check_frame(f, first.shape, what=f"frame {i}")
        stack = np.stack(frames)
    if stack.ndim == 3:  # grey frames: one channel
        stack = stack[..., None]
    if stack.ndim != 4 or stack.shape[0] == 0 or 0 in stack.shape:
        raise FrameError(f"expected frames of shape (N, H, W, C), got {stack.shape}")
    if stack.dtype != np.uint8:
        raise FrameError(f"expected uint8 frames, got {stack.dtype}")
    return stack


def _em_chunk(x8: np.ndarray, iterations: int, min_sigma: float):
    """EM for K = 2 on ``x8`` (N, ...) uint8; returns (weight, mean, sigma), each (2, ...).

    Every pixel and channel is its own 1-D problem; all run at once as array operations.
    """
    n = x8.shape[0]
    x = x8.astype(np.float32)
    # Centre each pixel on its mean: the quadratic E-step below then works on small numbers,
    # so float32 loses nothing to cancellation.
    centre = x.mean(axis=0)
    x -= centre
    sum_x = x.sum(axis=0)  # ~0, but exact for the complement below
    sum_x2 = np.einsum("i...,i...->...", x, x)
    var_floor = np.float32(min_sigma**2)

    # k-means-like init: split each pixel's samples at its mean (between the modes when the
    # pixel is bimodal, whatever the modes' weights; a median would sit inside the bigger one).
    upper = (x > 0).astype(np.float32)
    resp = upper
    r = np.empty_like(x)
    for it in range(iterations + 1):
        n1 = np.maximum(resp.sum(axis=0), 1e-3)
        n0 = np.maximum(n - n1, 1e-3)
        s1 = np.einsum("i...,i...->...", resp, x)
        q1 = np.einsum("i...,i...,i...->...", resp, x, x)
        m1, m0 = s1 / n1, (sum_x - s1) / n0
        v1 = np.maximum(q1 / n1 - m1 * m1, var_floor)
        v0 = np.maximum((sum_x2 - q1) / n0 - m0 * m0, var_floor)
        w1, w0 = n1 / n, n0 / n
        if it == iterations:
            break
        # E-step: log(p1/p0) is quadratic in x, d = a + x (b + c x); resp = sigmoid(d).
        c = 0.5 / v0 - 0.5 / v1
        b = m1 / v1 - m0 / v0
        a = np.log(w1 / w0) - 0.5 * np.log(v1 / v0) - 0.5 * m1 * m1 / v1 + 0.5 * m0 * m0 / v0
        np.multiply(x, c, out=r)
        r += b
        r *= x
        r += a
        np.negative(r, out=r)
        with np.errstate(over="ignore"):  # exp overflow -> inf -> resp 0, which is right
            np.exp(r, out=r)
        r += 1.0
        np.reciprocal(r, out=r)
        resp = r
    weight = np.stack([w0, w1])
    mean = np.stack([m0, m1]) + centre
    sigma = np.sqrt(np.stack([v0, v1]))
    return weight, mean, sigma


def fit_mixture(
    frames,
    iterations: int = EM_ITERATIONS,
    min_sigma: float = MIN_SIGMA,
    workers: int | None = None,
) -> Mixture:
    """Fit K = 2 Gaussians per pixel and channel by EM to ``frames`` (N, H, W, C) uint8.

    Works in row chunks on a thread pool (numpy releases the GIL), so memory stays near
    ``workers x`` one chunk's float32 copy rather than the whole stack's 2.8 GB.
    """
    stack = _as_stack(frames)
    _, h, w, c = stack.shape
    weight = np.empty((2, h, w, c), np.float32)
    mean = np.empty_like(weight)
    sigma = np.empty_like(weight)

    def work(y0: int) -> None:
        y1 = min(y0 + CHUNK_ROWS, h)
        wt, mu, sd = _em_chunk(stack[:, y0:y1], iterations, min_sigma)
        weight[:, y0:y1], mean[:, y0:y1], sigma[:, y0:y1] = wt, mu, sd

    workers = workers or os.cpu_count() or 1
    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(work, range(0, h, CHUNK_ROWS)))
    return Mixture(weight, mean, sigma)


# --------------------------------------------------------------------------------------------
# Run-time test


def _check_frame(frame, shape, what: str = "frame") -> np.ndarray:
    """``frame`` as a uint8 array of ``shape`` (H, W, C), or a FrameError that says why not."""
    if frame is None:
        raise FrameError(f"{what} is missing (None)")
    if not isinstance(frame, np.ndarray):
        raise FrameError(f"{what} is a {type(frame).__name__}, expected a numpy array")
    if frame.size == 0:
        raise FrameError(f"{what} is empty: shape {frame.shape}")
    if frame.dtype != np.uint8:
        raise FrameError(f"{what} has dtype {frame.dtype}, expected uint8")
    if frame.ndim == 2:
        frame = frame[..., None]
    if shape is not None and frame.shape != tuple(shape):
        raise FrameError(f"{what} has shape {frame.shape}, expected {tuple(shape)}")
    if frame.ndim != 3:
        raise FrameError(f"{what} has shape {frame.shape}, expected (H, W, C)")
    return frame


def _in_range(f: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """uint8 mask, 255 where every channel of ``f`` lies in [lo, hi]."""
    if cv2 is not None and f.shape[2] <= 4:
        return cv2.inRange(f, lo, hi)
    return np.where(((f >= lo) & (f <= hi)).all(axis=2), np.uint8(255), np.uint8(0))


def _bounds(centre: np.ndarray, half_width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int16 [lower, upper] holding exactly the integers v with |v - centre| <= half_width."""
    return _integer_interval(centre - half_width, centre + half_width)


def _integer_interval(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int16 [lower, upper]: the uint8 values v with lo <= v <= hi."""
    lower = np.clip(np.ceil(lo), 0, 255).astype(np.int16)
    upper = np.clip(np.floor(hi), 0, 255).astype(np.int16)
    return lower, upper


def _two_state_intervals(lo_a, hi_a, lo_b, hi_b, second):
    """(lower, upper, gap_lower, gap_upper) of a pixel whose background is component a's
    interval, or where ``second`` both components' (their hull less the integers strictly
    between them when they are disjoint; gap 255 > 0 where there is none)."""
    lower = np.where(second, np.minimum(lo_a, lo_b), lo_a)
    upper = np.where(second, np.maximum(hi_a, hi_b), hi_a)
    a_first = hi_a < lo_b
    gap_lo = np.where(a_first, hi_a + 1, hi_b + 1)
    gap_hi = np.where(a_first, lo_b - 1, lo_a - 1)
    has_gap = second & (gap_lo <= gap_hi)
    return lower, upper, np.where(has_gap, gap_lo, 255), np.where(has_gap, gap_hi, 0)


class _IntervalBackground:
    """A background given per pixel and channel as an interval, less an optional gap inside it.

    A channel value v is background when ``lower <= v <= upper`` and not
    ``gap_lower <= v <= gap_upper``; a pixel is background when all its channels are. An empty
    gap is stored as lower 255 > upper 0, which nothing matches. The gap is how two disjoint
    background intervals (a lamp's two states) become one interval test plus a hole.
    """

    kind = ""
    # Whether the frames it was fitted to had their GI gain divided out (normalise_frames):
    # then it is only used behind the GI correction (pipeline.vision.build.compensated).
    gi_normalised = False

    def __init__(self, lower, upper, gap_lower=None, gap_upper=None):
        self.lower = np.ascontiguousarray(lower, np.uint8)
        self.upper = np.ascontiguousarray(upper, np.uint8)
        self.gap_lower = self.gap_upper = None
        if gap_lower is not None and np.any(np.asarray(gap_lower) <= np.asarray(gap_upper)):
            self.gap_lower = np.ascontiguousarray(gap_lower, np.uint8)
            self.gap_upper = np.ascontiguousarray(gap_upper, np.uint8)
            # Summed-area table of pixels with a gap: a search region away from every lamp
            # skips the gap test (half the cost) after an O(1) look-up.
            has_gap = (self.gap_lower <= self.gap_upper).any(axis=2)
            self._gap_sum = np.zeros((has_gap.shape[0] + 1, has_gap.shape[1] + 1), np.int32)
            np.cumsum(np.cumsum(has_gap, axis=0, dtype=np.int32), axis=1, out=self._gap_sum[1:, 1:])
            # Lamps cover a small part of a playfield: on a full frame, testing just their
            # values (a gather) beats a second dense pass while they are under ~1/4 of it.
            idx = np.flatnonzero(self.gap_lower <= self.gap_upper)
            self._sparse = idx.size < SPARSE_GAP_FRACTION * self.gap_lower.size
            if self._sparse:
                self._gap_idx = idx
                self._gap_pixel = idx // self.shape[2]
                self._gap_lo = self.gap_lower.reshape(-1)[idx]
                self._gap_hi = self.gap_upper.reshape(-1)[idx]

    @property
    def shape(self) -> tuple[int, int, int]:
        """Frame shape (H, W, C) this model accepts."""
        return self.lower.shape

    def _crop(self, region: Region | None) -> tuple[slice, slice]:
        h, w = self.shape[:2]
        if region is None:
            return slice(0, h), slice(0, w)
        x, y, rw, rh = (int(v) for v in region)
        # Clip to the frame: a search square around a ball near the edge runs off it.
        x0, y0 = min(max(x, 0), w), min(max(y, 0), h)
        x1, y1 = min(max(x + rw, x0), w), min(max(y + rh, y0), h)
        return slice(y0, y1), slice(x0, x1)

    def _gaps_in(self, rows: slice, cols: slice) -> bool:
        """Whether any pixel in the rectangle has a gap in its background interval."""
        s = self._gap_sum
        total = s[rows.stop, cols.stop] - s[rows.start, cols.stop]
        return bool(total - s[rows.stop, cols.start] + s[rows.start, cols.start] > 0)

    def foreground(self, frame: np.ndarray, region: Region | None = None) -> np.ndarray:
        """uint8 mask, 255 where ``frame`` is foreground, 0 where background.

        ``frame`` is always the whole frame; with ``region`` = (x, y, width, height) only that
        rectangle (clipped to the frame) is tested and the mask has the rectangle's size.
        """
        frame = _check_frame(frame, self.shape)
        rows, cols = self._crop(region)
        return self.test_crop(frame[rows, cols], rows, cols, frame)

    def test_crop(
        self, f: np.ndarray, rows: slice, cols: slice, frame: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`foreground` of ``f``, the crop ``[rows, cols]`` of a frame already checked
        (``frame``, where given, is that whole frame: it allows the sparse lamp test)."""
        h, w, c = f.shape
        if f.size == 0:
            return np.zeros((h, w), np.uint8)
        lo, hi = self.lower[rows, cols], self.upper[rows, cols]
        gap = self.gap_lower is not None and self._gaps_in(rows, cols)
        if gap and self._sparse and frame is not None and f.shape == frame.shape:
            bg = _in_range(f, lo, hi)
            v = np.take(np.ascontiguousarray(frame).reshape(-1), self._gap_idx)
            in_gap = (v >= self._gap_lo) & (v <= self._gap_hi)
            bg.reshape(-1)[self._gap_pixel[in_gap]] = 0
            return np.bitwise_not(bg, out=bg)
        if cv2 is None or c > 4:
            bg = ((f >= lo) & (f <= hi)).all(axis=2)
            if gap:
                in_gap = (f >= self.gap_lower[rows, cols]) & (f <= self.gap_upper[rows, cols])
                bg &= ~in_gap.any(axis=2)
            return np.where(bg, np.uint8(0), np.uint8(255))
        bg = cv2.inRange(f, lo, hi)  # 255 where every channel is inside
        if gap:
            # Per channel (a 1-channel view of the same bytes), then "no channel in its gap"
            # as a second joint inRange on the per-channel mask read as C channels.
            flat = (h, w * c)
            in_gap = cv2.inRange(
                f.reshape(flat),
                self.gap_lower[rows, cols].reshape(flat),
                self.gap_upper[rows, cols].reshape(flat),
            )
            none = cv2.inRange(in_gap.reshape(h, w, c), (0,) * c, (0,) * c)
            cv2.bitwise_and(bg, none, dst=bg)
        return cv2.bitwise_not(bg, dst=bg)

    def _subset(self, index) -> _IntervalBackground:
        """The model at the pixels ``index`` selects (a numpy index into (H, W))."""
        gap = self.gap_lower is not None
        return _IntervalBackground(
            self.lower[index],
            self.upper[index],
            self.gap_lower[index] if gap else None,
            self.gap_upper[index] if gap else None,
        )

    def coarse(self, stride: int) -> _CoarseInterval:
        """The model read at every ``stride``-th pixel (the tracker's strided passes)."""
        return _CoarseInterval(self._subset(np.s_[::stride, ::stride]), stride)

    def sampler(self, xs: np.ndarray, ys: np.ndarray) -> PixelSamples:
        """The foreground test of just the pixels (``xs``, ``ys``) (a flipper's zone)."""
        return PixelSamples(self, xs, ys)

    @property
    def compiled(self) -> kernel.CompiledModel | None:
        """The model for the C kernel, made on first use (None where it is not built)."""
        if "_compiled" not in self.__dict__:
            ok = kernel.COMPILED and self.shape[2] == 3
            self._compiled = (
                kernel.CompiledModel(self.lower, self.upper, self.gap_lower, self.gap_upper)
                if ok
                else None
            )
        return self._compiled

    def binary(self, image, region, level: int, vote: int, masks, stride: int = 1):
        """Steps 1-3 at every ``stride``-th pixel of ``region`` (on the stride grid; this
        model read at that stride) in one C pass: the test above ``level``, ``vote`` of the
        3x3 too, inside the full-frame ``masks``; None without the C kernel."""
        if self.compiled is None:
            return None
        r = clip_region(region, image.shape)
        return self.compiled.binary(
            image, r, stride, (0, 0), kernel.IDENTITY_LUT, False, level, vote, masks
        )

    def _arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def save(self, path: Path) -> None:
        """Write the model to ``path`` (.npz), atomically."""
        arrays = {
            "kind": np.array(self.kind),
            "gi_normalised": np.array(bool(self.gi_normalised)),
            **self._arrays(),
        }

        def write(tmp: str) -> None:
            # A file object, not a name: np.savez would append ".npz" to the temporary name.
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)

        atomic_write(Path(path), write)


class _CoarseInterval:
    """An interval model at every ``stride``-th pixel: ``foreground`` of a whole strided frame,
    ``region_foreground`` of a region of the full frame (starting on the stride grid)."""

    def __init__(self, model: _IntervalBackground, stride: int):
        self.model, self.stride = model, stride

    def foreground(self, image: np.ndarray, region: Region | None = None) -> np.ndarray:
        return self.model.foreground(image, region)

    def region_foreground(self, image: np.ndarray, region: Region) -> np.ndarray:
        """0 / 255 at the pixels (x + i s, y + j s) of ``region`` = (x, y, w, h)."""
        return self.model.test_crop(*grid_crop(image, region, self.stride))

    def binary(self, image, region: Region, level: int, vote: int, masks):
        """:meth:`_IntervalBackground.binary` of ``region`` at this stride."""
        return self.model.binary(image, region, level, vote, masks, self.stride)

    def acquire(self, image: np.ndarray, level: int, vote: int, masks):
        """The whole frame's :meth:`binary` (step 9b's pass); None without the C kernel."""
        return self.binary(image, (0, 0, image.shape[1], image.shape[0]), level, vote, masks)


def grid_crop(image: np.ndarray, region: Region, stride: int, shift: tuple[int, int] = (0, 0)):
    """(samples, rows, cols): every ``stride``-th pixel of ``region`` = (x, y, w, h) of
    ``image``, read from ``shift`` (dx, dy) away (a shaken camera), and where they sit in a
    model read at that stride (x, y multiples of it)."""
    x, y, w, h = region
    if x % stride or y % stride:
        raise ValueError(f"region {region} does not start on the stride-{stride} grid")
    src = sample(image, (x + shift[0], y + shift[1], w, h), stride)
    gy, gx = y // stride, x // stride
    return src, slice(gy, gy + src.shape[0]), slice(gx, gx + src.shape[1])


class PixelSamples:
    """A model's foreground test of a fixed set of pixels, with the model's values there
    copied out once: a few hundred pixels tested each frame read only those pixels."""

    def __init__(self, model: _IntervalBackground, xs: np.ndarray, ys: np.ndarray):
        self.xs, self.ys = np.asarray(xs, np.intp), np.asarray(ys, np.intp)
        # The model at the pixels, as an (N, 1, C) "image" its own test reads.
        self.model = _IntervalBackground(
            *(None if a is None else np.ascontiguousarray(a[self.ys, self.xs][:, None])
              for a in (model.lower, model.upper, model.gap_lower, model.gap_upper))
        )  # fmt: skip
        self._rows, self._cols = slice(0, self.xs.size), slice(0, 1)

    def read(self, image: np.ndarray, shift: tuple[int, int] = (0, 0)) -> np.ndarray:
        """The pixels' values (N, 1, C), each from ``shift`` (dx, dy) away (clipped)."""
        h, w, c = image.shape
        xs = np.clip(self.xs + shift[0], 0, w - 1)
        ys = np.clip(self.ys + shift[1], 0, h - 1)
        return np.ascontiguousarray(image).reshape(-1, c).take(ys * w + xs, axis=0)[:, None]

    def test(self, values: np.ndarray) -> np.ndarray:
        """0 / 255 per pixel for ``values`` (N, 1, C)."""
        return self.model.test_crop(values, self._rows, self._cols).reshape(-1)

    def foreground(self, image: np.ndarray) -> np.ndarray:
        if self.model.compiled is not None:  # the pixels' (n, 1) grid, read in C
            if self.model.compiled.pixels is None:
                self.model.compiled.locate(self.xs, self.ys)
            return self.model.compiled.test_pixels(image)
        return self.test(self.read(image))


class AveragingBackground(_IntervalBackground):
    """Eq 4.2: the mean of N frames; foreground where |frame - mean| > threshold in any channel."""

    kind = "averaging"

    def __init__(self, mean: np.ndarray, threshold: float = 25.0):
        self.mean = np.asarray(mean, np.float32)
        self.threshold = float(threshold)
        # |v - mean| > t  <=>  v outside [mean - t, mean + t]: the same interval test as GMM.
        super().__init__(*_bounds(self.mean, np.float32(self.threshold)))

    @classmethod
    def fit(cls, frames, threshold: float = 25.0) -> AveragingBackground:
        """Average ``frames`` (N, H, W, C) uint8 (or a list of (H, W, C) frames)."""
        stack = _as_stack(frames)
        mean = np.zeros(stack.shape[1:], np.float64)
        for f in stack:  # per frame: a float copy of the whole stack would be 2.8 GB
            mean += f
        return cls((mean / len(stack)).astype(np.float32), threshold)

    def _arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean, "threshold": np.array(self.threshold)}


class GMMBackground(_IntervalBackground):
    """Eq 4.3: per pixel and channel a K = 2 mixture, of which the background part is tested.

    The components are ordered by weight/sigma, highest first; the first is the background
    (the thesis' rule). As in Stauffer and Grimson (and OpenCV's MOG2, whose default this is),
    the second also counts as background while the first holds less than ``background_ratio``
    of the weight: a lamp that is on 40% of the time then stays background in both states. With
    ``background_ratio=0`` only the first component is background, the thesis' literal rule.
    A value is background within ``k_sigma`` sigma of a background component.
    """

    kind = "gmm"

    def __init__(self, mixture: Mixture, k_sigma: float = 2.5, background_ratio: float = 0.9):
        score = mixture.weight / mixture.sigma
        order = (score[1] > score[0]).astype(np.intp)[None]
        order = np.concatenate([order, 1 - order])
        take = lambda a: np.take_along_axis(np.asarray(a, np.float32), order, axis=0)  # noqa: E731
        self.mixture = Mixture(take(mixture.weight), take(mixture.mean), take(mixture.sigma))
        self.k_sigma = float(k_sigma)
        self.background_ratio = float(background_ratio)
        m = self.mixture
        lo_a, hi_a = _bounds(m.mean[0], self.k_sigma * m.sigma[0])
        lo_b, hi_b = _bounds(m.mean[1], self.k_sigma * m.sigma[1])
        second = m.weight[0] < self.background_ratio
        super().__init__(*_two_state_intervals(lo_a, hi_a, lo_b, hi_b, second))

    @property
    def mean(self) -> np.ndarray:
        """Mean of the first (thesis) background component, (H, W, C)."""
        return self.mixture.mean[0]

    @property
    def sigma(self) -> np.ndarray:
        """Sigma of the first (thesis) background component, (H, W, C)."""
        return self.mixture.sigma[0]

    @classmethod
    def fit(
        cls,
        frames,
        k_sigma: float = 2.5,
        background_ratio: float = 0.9,
        iterations: int = EM_ITERATIONS,
        min_sigma: float = MIN_SIGMA,
        workers: int | None = None,
    ) -> GMMBackground:
        """Fit by EM to ``frames`` (N, H, W, C) uint8; the thesis uses N = 100."""
        mixture = fit_mixture(frames, iterations, min_sigma, workers)
        return cls(mixture, k_sigma, background_ratio)

    def _arrays(self) -> dict[str, np.ndarray]:
        m = self.mixture
        return {
            "weight": m.weight,
            "mean": m.mean,
            "sigma": m.sigma,
            "k_sigma": np.array(self.k_sigma),
            "background_ratio": np.array(self.background_ratio),
        }


def load_background(path: Path) -> AveragingBackground | GMMBackground:
    """Read a model written by ``save``; a ValueError names the file if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            kind = str(z["kind"])
            model = None
            if kind == AveragingBackground.kind:
                model = AveragingBackground(z["mean"], float(z["threshold"]))
            elif kind == GMMBackground.kind:
                mixture = Mixture(z["weight"], z["mean"], z["sigma"])
                model = GMMBackground(mixture, float(z["k_sigma"]), float(z["background_ratio"]))
            if model is not None:
                model.gi_normalised = bool(z["gi_normalised"]) if "gi_normalised" in z else False
                return model
    except (BadZipFile, KeyError, OSError, EOFError, ValueError) as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise ValueError(f"{path} is not a readable background model: {e}") from e
    raise ValueError(f"{path}: unknown background model kind {kind!r}")


class BackgroundParams(BaseModel):
    """params.yaml ``background:``: the empty-table frames and the models fitted to them."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 21  # the simulated machine's (lamp patterns); the GI normalisation's sampling
    frames: int = Field(100, ge=2)  # N, the thesis' 100
    k_sigma: float = Field(2.5, gt=0)  # foreground beyond this many sigma (thesis: 2.5)
    min_sigma: float = Field(MIN_SIGMA, gt=0)  # a component's sigma floor (MOG2's: 2)
    background_ratio: float = Field(0.9, ge=0, le=1)  # 0: the thesis' one-component rule
    averaging_threshold: float = Field(25.0, gt=0)  # eq 4.2 peer: grey levels
    # Where the GMM fitted on half the frames calls more than this share of the other half
    # foreground (a compressed camera's artefacts, a noisy sensor: sigma estimated from a
    # few frames falls short), k_sigma is raised in steps of 0.25, up to twice its value,
    # until it does not (:func:`held_out_k_sigma`). None: k_sigma as set.
    max_empty_foreground: float | None = Field(None, gt=0, lt=1)


def held_out_k_sigma(frames: np.ndarray, p: BackgroundParams) -> float:
    """The smallest k in k_sigma, k_sigma + 0.25, ... 2 k_sigma at which a GMM fitted on the
    even frames calls at most ``p.max_empty_foreground`` of the odd frames foreground (the
    mean share of pixels); 2 k_sigma where none does. ``frames`` are ready to fit (GI
    divided out where the profile does so). An empty frame held out is what the tracker
    meets in play: its false foreground is what the threshold must keep small."""
    fit, held = frames[0::2], frames[1::2]
    mixture = fit_mixture(fit, min_sigma=p.min_sigma)
    k = p.k_sigma
    while k < 2 * p.k_sigma:
        model = GMMBackground(mixture, k, p.background_ratio)
        share = float(np.mean([np.count_nonzero(model.foreground(f) == 255) for f in held]))
        if share / held[0][..., 0].size <= p.max_empty_foreground:
            return k
        k += 0.25
    return 2 * p.k_sigma


def fit_backgrounds(frames: np.ndarray, p: BackgroundParams, gi_normalise: bool):
    """The GMM (eq 4.3) and averaging (eq 4.2) models of empty-table ``frames`` (N, H, W, C),
    each frame's GI gain divided out first when ``gi_normalise`` (the loop profile's
    ``perception.gi_compensation``): what the background stage and ``rig background`` fit.
    The GMM's threshold is ``p.k_sigma``, or :func:`held_out_k_sigma`'s where
    ``p.max_empty_foreground`` is set (its ``k_sigma`` says which)."""
    from pipeline.vision.illumination import normalise_frames

    if gi_normalise:
        frames = normalise_frames(frames, seed=p.seed)
    k_sigma = p.k_sigma
    if p.max_empty_foreground is not None and len(frames) >= 4:
        k_sigma = held_out_k_sigma(frames, p)
    gmm = GMMBackground.fit(
        frames, k_sigma=k_sigma, background_ratio=p.background_ratio, min_sigma=p.min_sigma
    )
    avg = AveragingBackground.fit(frames, threshold=p.averaging_threshold)
    gmm.gi_normalised = avg.gi_normalised = bool(gi_normalise)
    return gmm, avg
