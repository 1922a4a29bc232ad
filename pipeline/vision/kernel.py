"""The background test in C: gain, interval, gap and shadow test fused in one pass.

``kernel.c`` (compiled at install time into ``pipeline.vision._kernel``) runs per pixel what
:class:`~pipeline.vision.illumination.GainCompensated` does with one numpy or OpenCV pass per
operation: on the few thousand pixels of a tracked frame those passes cost more in calls and
temporaries than in tests. Its labels are the numpy path's, bit for bit (the tests compare
the two); where the extension is not built, or ``PINBALL_KERNEL=python``, that path runs.
"""

from __future__ import annotations

import os

import numpy as np

Region = tuple[int, int, int, int]  # as pipeline.vision.steps (which imports this module)

try:
    if os.environ.get("PINBALL_KERNEL") == "python":
        raise ImportError("PINBALL_KERNEL=python")
    from pipeline.vision._kernel import ffi, lib  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - depends on the install
    ffi = lib = None

COMPILED = lib is not None
if COMPILED:
    lib.vk_init()
# Record flags, as in kernel.h.
_GAP, _SECOND = 1, 2


def gain_lut(inverse_gain: np.ndarray) -> np.ndarray:
    """(3, 256) uint8: each channel's value times its ``inverse_gain``, rounded to nearest
    even and saturated, in float32 (what ``cv2.transform`` with that diagonal gives), and
    255 kept 255 (a clipped value: :func:`pipeline.vision.illumination.undo_gain`)."""
    v = np.arange(256, dtype=np.float32)[None, :] * np.asarray(inverse_gain, np.float32)[:, None]
    lut = np.clip(np.rint(v), 0, 255).astype(np.uint8)
    lut[:, 255] = 255
    return np.ascontiguousarray(lut)


IDENTITY_LUT = gain_lut(np.ones(3, np.float32))


def _ptr(a: np.ndarray | None):
    return ffi.NULL if a is None else ffi.from_buffer("uint8_t[]", a)


class CompiledModel:
    """A background model on a grid of pixels (the frame, every s-th pixel, or a list) for
    the C kernel: per pixel its interval (``lower``/``upper``), optional gap and shadow
    bounds (:func:`~pipeline.vision.illumination.shadow_bounds`' entries: the unlit state's
    ``(ref, lo, hi, ...)``, a lit lamp's ``(ref, ...)``; none: no shadow test) with the
    test's ``spread``, ``lit``, ``ratio`` and ``dark_slack``. Arrays are (h, w, 3) uint8.
    ``lamp_gain`` is the frame's inverse GI gain (float32, 3), which the owner updates in
    place; a lit lamp's reference is scaled by it."""

    def __init__(
        self,
        lower,
        upper,
        gap_lower=None,
        gap_upper=None,
        bounds=(),
        spread=0.12,
        lit=25.0,
        ratio=(0.2, 0.98),
        dark_slack=8.0,
        lamp_gain: np.ndarray | None = None,
    ):
        if not COMPILED:
            raise RuntimeError(
                "the C vision kernel is not built: reinstall with `pip install -e .`"
            )
        lower, upper = np.asarray(lower, np.uint8), np.asarray(upper, np.uint8)
        if lower.ndim != 3 or lower.shape[2] != 3:
            raise ValueError(f"the C kernel tests 3-channel models, not {lower.shape}")
        h, w, _ = lower.shape
        rec = np.zeros((h, w, 16), np.uint8)
        rec[..., 0:3], rec[..., 3:6] = lower, upper
        flags = np.zeros((h, w), np.uint8)
        if gap_lower is not None:
            gap_lower = np.ascontiguousarray(gap_lower, np.uint8)
            gap_upper = np.ascontiguousarray(gap_upper, np.uint8)
            flags |= np.where((gap_lower <= gap_upper).any(axis=2), _GAP, 0).astype(np.uint8)
        bounds = bounds[:2]
        if bounds:
            for k, a in enumerate(bounds[0][:3]):
                rec[..., 7 + 3 * k : 10 + 3 * k] = a
        second = None
        if len(bounds) == 2:
            second = np.ascontiguousarray(bounds[1][0], np.uint8)
            differs = (second != bounds[0][0]).any(axis=2)
            flags |= np.where(differs, _SECOND, 0).astype(np.uint8)
        rec[..., 6] = flags
        self.lower, self.upper, self.gap_lower, self.gap_upper = lower, upper, gap_lower, gap_upper
        self.bounds, self.spread, self.lit = bounds, float(spread), float(lit)
        self.ratio, self.dark_slack = (float(ratio[0]), float(ratio[1])), float(dark_slack)
        # The frame's inverse GI gain, for a lit lamp's shadow test: the owner writes it in
        # place each frame, and the strided and sampled copies share it.
        self.lamp_gain = np.ones(3, np.float32) if lamp_gain is None else lamp_gain
        if self.lamp_gain.dtype != np.float32 or self.lamp_gain.shape != (3,):
            raise ValueError("lamp_gain must be a float32 array of 3 (the inverse gain)")
        self.shape = (h, w, 3)
        self.pixels = None  # (xs, ys) int32 where the grid is a list of pixels (locate)
        m = ffi.new("vk_model *")
        m.rec = _ptr(rec)
        m.gap_lower, m.gap_upper, m.ref2 = _ptr(gap_lower), _ptr(gap_upper), _ptr(second)
        m.lamp_gain = ffi.cast("float *", ffi.from_buffer(self.lamp_gain))
        m.h, m.w, m.shadows, m.spread, m.lit = h, w, int(bool(bounds)), spread, lit
        m.ratio_lo, m.ratio_hi, m.dark_slack = *self.ratio, self.dark_slack
        self._m = m
        # The struct points into these: they live as long as it does.
        self._arrays = [rec, gap_lower, gap_upper, second, self.lamp_gain]

    def _subset(self, index) -> CompiledModel:
        def take(a):
            return None if a is None else np.ascontiguousarray(a[index])

        return CompiledModel(
            take(self.lower),
            take(self.upper),
            take(self.gap_lower),
            take(self.gap_upper),
            [tuple(take(a) for a in b[:3] if a is not None) for b in self.bounds],
            self.spread,
            self.lit,
            self.ratio,
            self.dark_slack,
            self.lamp_gain,
        )

    def coarse(self, stride: int) -> CompiledModel:
        """The model at every ``stride``-th pixel."""
        return self._subset(np.s_[::stride, ::stride])

    def samples(self, xs: np.ndarray, ys: np.ndarray) -> CompiledModel:
        """The model at the pixels (``xs``, ``ys``), as an (n, 1) grid for :meth:`test_pixels`."""
        ys, xs = np.asarray(ys, np.intp), np.asarray(xs, np.intp)
        return self._subset((ys[:, None], xs[:, None])).locate(xs, ys)

    def locate(self, xs: np.ndarray, ys: np.ndarray) -> CompiledModel:
        """This (n, 1) grid as the frame's pixels (``xs``, ``ys``), for :meth:`test_pixels`."""
        if self.shape[:2] != (len(xs), 1) or len(ys) != len(xs):
            raise ValueError(f"a {self.shape[:2]} grid is not {len(xs)} pixels")
        self.pixels = (np.ascontiguousarray(xs, np.int32), np.ascontiguousarray(ys, np.int32))
        self._pixel_bufs = tuple(ffi.from_buffer("int32_t[]", a) for a in self.pixels)
        return self

    def _grid(self, image: np.ndarray, region: Region, stride: int, shift: tuple[int, int]):
        """The kernel's (image, ih, iw, x0, y0, s, dx, dy, gx, gy, h, w) arguments for
        ``region`` at ``stride``, and the (h, w) it gives."""
        x, y, w, h = region
        s = stride
        gh, gw = -(-h // s), -(-w // s)
        if x % s or y % s or y // s + gh > self.shape[0] or x // s + gw > self.shape[1]:
            raise ValueError(f"region {region} at stride {s} is off this {self.shape} grid")
        ih, iw = image.shape[:2]
        args = (_image(image), ih, iw, x, y, s, shift[0], shift[1], x // s, y // s, gh, gw)
        return args, (gh, gw)

    def foreground(
        self,
        image: np.ndarray,
        region: Region,
        stride: int = 1,
        shift: tuple[int, int] = (0, 0),
        lut: np.ndarray = IDENTITY_LUT,
        shadows: bool = True,
    ) -> np.ndarray:
        """0 / 255 (127: shadow, with ``shadows``) at every ``stride``-th pixel of ``region``
        (x, y, w, h) of ``image`` (x, y multiples of the stride: this model's cells
        (x / s, y / s) on), each read from ``shift`` (dx, dy) away, clamped to the frame, and
        corrected by ``lut`` (:func:`gain_lut`)."""
        args, shape = self._grid(image, region, stride, shift)
        out = np.empty(shape, np.uint8)
        lib.vk_foreground(self._m, *args, _ro(lut), int(shadows), _rw(out))
        return out

    def binary(
        self,
        image: np.ndarray,
        region: Region,
        stride: int,
        shift: tuple[int, int],
        lut: np.ndarray,
        shadows: bool,
        level: int,
        vote: int,
        masks: list[np.ndarray],
    ) -> np.ndarray:
        """Steps 1-3 (and 8) at once: :meth:`foreground`'s labels above ``level``, with
        ``vote`` of their 3x3 too (:func:`pipeline.vision.steps.threshold`), and nonzero in
        each of ``masks`` (full-frame, in the model's pixels): 0 / 255."""
        args, shape = self._grid(image, region, stride, shift)
        head = (self._m, *args, _ro(lut), int(shadows), int(level), int(vote))
        return _masked_call(lib.vk_binary, head, masks, image.shape[:2], shape)

    def acquire(
        self,
        image: np.ndarray,
        stride: int,
        lut: np.ndarray,
        shadows: bool,
        level: int,
        vote: int,
        masks: list[np.ndarray],
    ) -> np.ndarray:
        """Step 9b's whole-frame pass on this model, ``image``'s every ``stride``-th pixel
        (no shift): the interval test, its 3x3 median (sensor noise voted away), the shadow
        test of what is left, then :meth:`binary`'s steps from the ``level`` on."""
        ih, iw = image.shape[:2]
        if (-(-ih // stride), -(-iw // stride)) != self.shape[:2]:
            raise ValueError(f"a {image.shape} frame at stride {stride} is not this {self.shape}")
        head = (self._m, _image(image), ih, iw, stride, _ro(lut), int(shadows), int(level),
                int(vote))  # fmt: skip
        return _masked_call(lib.vk_acquire, head, masks, (ih, iw), self.shape[:2])

    def test_pixels(
        self, image: np.ndarray, shift: tuple[int, int] = (0, 0), lut: np.ndarray = IDENTITY_LUT
    ) -> np.ndarray:
        """0 / 255 at the pixels of :meth:`samples` (no shadow test), each read from ``shift``
        away (clamped) and corrected by ``lut``."""
        if self.pixels is None:
            raise ValueError("test_pixels needs the grid's pixels: samples() or locate()")
        n = self.pixels[0].size
        out = np.empty(n, np.uint8)
        lib.vk_samples(self._m, _image(image), image.shape[0], image.shape[1],
                       *self._pixel_bufs, n, shift[0], shift[1], _ro(lut), _rw(out))  # fmt: skip
        return out


def _ro(a: np.ndarray):
    return ffi.from_buffer("uint8_t[]", a, require_writable=False)


def _rw(a: np.ndarray):
    return ffi.from_buffer("uint8_t[]", a)


# Pointer arrays of the mask lists the passes were given last (the fixed mask, with each
# flipper mask): a tracked frame passes the same two or three lists every frame. Each entry
# holds its masks, so an id is not reused while it is kept.
_MASK_LISTS_KEPT = 16
_mask_lists: dict[tuple[int, ...], tuple] = {}


def _masks(masks: list[np.ndarray], shape: tuple[int, int]):
    """(const uint8_t *[], the number of masks) for full-frame uint8 masks."""
    key = tuple(id(m) for m in masks)
    hit = _mask_lists.get(key)
    if hit is not None:  # (the entry holds its masks: the same ids are the same arrays)
        return hit[1], len(masks)
    held = []
    for mask in masks:
        if mask.shape != shape or not mask.flags.c_contiguous or mask.dtype != np.uint8:
            raise ValueError(f"masks must be contiguous {shape} uint8, not {mask.shape}")
        held.append(_ro(mask))
    ptrs = ffi.new("const uint8_t *[]", len(held) or 1)
    for k, p in enumerate(held):
        ptrs[k] = p
    if len(_mask_lists) >= _MASK_LISTS_KEPT:
        _mask_lists.clear()
    _mask_lists[key] = (tuple(masks), ptrs, held)  # held: the buffers live as long as ptrs
    return ptrs, len(masks)


def _masked_call(fn, head: tuple, masks: list[np.ndarray], image_hw, shape) -> np.ndarray:
    """``fn(*head, masks, n_masks, scratch, out)``, the tail the fused passes share, with
    ``out`` and its scratch of ``shape`` made here; returns ``out`` (0 / 255)."""
    out, scratch = np.empty(shape, np.uint8), np.empty(shape, np.uint8)
    ptrs, n = _masks(masks, image_hw)
    _checked(fn(*head, ptrs, n, _rw(scratch), _rw(out)))
    return out


def _checked(rc: int) -> int:
    """A kernel call's result; its -1 (a scratch buffer it could not allocate) raised."""
    if rc < 0:
        raise MemoryError("the C vision kernel ran out of memory")
    return rc


def _f64(n: int):
    return ffi.new("double[]", n)


def refine_centroid(
    mask: np.ndarray,
    window: tuple[int, int, int, int],
    u: float,
    v: float,
    radius: float,
    iterations: int,
):
    """:func:`pipeline.vision.steps.refine_centroid`'s mean shift in the (x, y, w, h)
    ``window`` of ``mask`` from (``u``, ``v``) (window pixels): the centre, window pixels."""
    if not mask.flags.c_contiguous:
        mask = np.ascontiguousarray(mask)
    x, y, w, h = window
    pitch = mask.shape[1]
    base = ffi.cast("uint8_t *", ffi.from_buffer("uint8_t[]", mask, require_writable=False))
    uv = _f64(2)
    _checked(lib.vk_refine_centroid(base + (y * pitch + x), h, w, pitch, u, v, radius,
                                    iterations, uv))  # fmt: skip
    return uv[0], uv[1]


def fit_circle(points: np.ndarray, centre, radius: float, tol: float, iterations: int):
    """:func:`pipeline.vision.steps._fit_circle`'s iterations: (u, v, r, support), or None."""
    pts = np.ascontiguousarray(points, np.int32).reshape(-1, 2)
    n = len(pts)
    keep, fresh, out = ffi.new("uint8_t[]", n), ffi.new("uint8_t[]", n), _f64(3)
    support = lib.vk_fit_circle(
        ffi.from_buffer("int32_t[]", pts),
        n,
        centre[0],
        centre[1],
        radius,
        tol,
        iterations,
        keep,
        fresh,
        out,
    )
    return None if support < 0 else (out[0], out[1], out[2], support)


class GainSamples:
    """The frame's illumination gain per channel from fixed sample pixels: the upper median
    over the flat pixel indices ``pixels`` (int64) of the value over ``ref`` ((n, 3)
    float32). The kernel's buffers of the fixed arrays are made once, not each frame."""

    def __init__(self, pixels: np.ndarray, ref: np.ndarray):
        self.pixels = np.ascontiguousarray(pixels, np.int64)
        self.ref = np.ascontiguousarray(ref, np.float32)
        self._args = (ffi.from_buffer("int64_t[]", self.pixels), self.pixels.size,
                      ffi.from_buffer("float[]", self.ref))  # fmt: skip
        self._scratch = ffi.new("float[]", max(1, self.pixels.size))

    def measure(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gain (3,) float32, its :func:`gain_lut`) of ``image``."""
        g, lut = np.empty(3, np.float32), np.empty((3, 256), np.uint8)
        lib.vk_gain(_image(image), *self._args, ffi.from_buffer("float[]", g), self._scratch,
                    _rw(lut))  # fmt: skip
        return g, lut


class EdgeSamples:
    """The print's edge pixels (``xs``, ``ys``, int64) and their grey ``ref`` (float32),
    against which a shift of the camera is measured (see GainCompensated), with the frame's
    ``inverse_gain`` (float32, 3), which the owner updates in place each frame (a
    :class:`CompiledModel`'s ``lamp_gain``)."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, ref: np.ndarray, inverse_gain: np.ndarray):
        if inverse_gain.dtype != np.float32 or inverse_gain.shape != (3,):
            raise ValueError("inverse_gain must be a float32 array of 3 (the inverse gain)")
        self.xs, self.ys = np.ascontiguousarray(xs, np.int64), np.ascontiguousarray(ys, np.int64)
        self.ref = np.ascontiguousarray(ref, np.float32)
        self.inverse_gain = inverse_gain
        self._tail = (ffi.from_buffer("int64_t[]", self.xs), ffi.from_buffer("int64_t[]", self.ys),
                      self.xs.size)  # fmt: skip
        self._gain_ref = (
            ffi.from_buffer("float[]", inverse_gain),
            ffi.from_buffer("float[]", self.ref),
        )

    def cost(self, image: np.ndarray, shift: tuple[int, int]) -> float:
        """The mean absolute grey difference of the pixels read from ``shift`` away, the
        frame's gain divided out, against the reference."""
        return lib.vk_edge_cost(_image(image), image.shape[1], *self._tail, shift[0], shift[1],
                                *self._gain_ref)  # fmt: skip


# The last frame read and its buffer, one tuple (threads read it whole): a tracked frame
# passes one image to the kernel ~10 times, and wrapping it costs as much as a zone's test.
_last_image: tuple = (None, None)


def _image(image: np.ndarray):
    global _last_image
    last = _last_image
    if image is last[0]:
        return last[1]
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"the C kernel reads (H, W, 3) uint8 frames, not {image.shape}")
    buf = ffi.from_buffer("uint8_t[]", np.ascontiguousarray(image), require_writable=False)
    if image.flags.c_contiguous:  # (a copy would not see what the caller writes into image)
        _last_image = (image, buf)
    return buf
