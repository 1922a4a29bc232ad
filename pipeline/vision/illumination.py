"""General-illumination (GI) compensation for the fixed background models.

A commercial machine's GI changes colour during play (thesis 4.2.2: "frequent lighting and
colour changes"); the synthetic camera drifts each channel's gain by up to ~12% over
seconds. A background model fitted once, as the thesis' is, then calls most of the table
foreground. GI acts on the playfield as a per-channel gain, so it is measured on each frame
as the median ratio of a few hundred steady pixels to the model's mean, and divided out
before the background test: a crop costs one ``cv2.transform`` of its own pixels.

The same estimate normalises the N training frames to a common GI before the model is
fitted (:func:`normalise_frames`), so that the model's spread is the table's, not the GI's.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.vision import kernel
from pipeline.vision.background import (
    PixelSamples,
    _integer_interval,
    _IntervalBackground,
    _two_state_intervals,
    grid_crop,
)
from pipeline.vision.flicker import RowBands
from pipeline.vision.steps import Region, clip_region, crop

# Pixels darker than this carry too little signal for a ratio; brighter ones may clip.
_DIM, _BRIGHT = 40.0, 225.0
# A background interval this narrow (grey levels) is sensor noise around one steady colour.
_STEADY_WIDTH = 30
# Shadow test: channels darker than this carry no usable ratio; they must only not brighten.
_SHADOW_LIT, _SHADOW_DARK_SLACK = 25.0, 8.0
# Under one in this many foreground pixels, the shadow test reads just those pixels.
_SPARSE_SHADOWS = 8
# GI and shake are measured on every this-many-th row (see GainCompensated).
_SAMPLE_ROWS = 32
# 1 / max(m, 1) per uint8 reference m: the ratio's divisor, looked up (also in the C kernel).
_RECIPROCAL = np.float32(1.0) / np.maximum(np.arange(256, dtype=np.float32), np.float32(1.0))
# Background states closer than this (grey levels) are one colour for the shadow test.
_STATE_GAP = 4.0
# Median grey difference on the print's edges below which the camera has not moved.
_STILL_COST = 4.0


def steady_pixels(
    mean: np.ndarray,
    usable: np.ndarray | None = None,
    n: int = 1024,
    seed: int = 0,
) -> list[np.ndarray]:
    """Per channel, flat indices (into an (H*W*C,) view) of up to ``n`` values to measure
    that channel's GI gain on: ``mean`` (H, W, C) within a well-lit range there, and
    ``usable`` (H, W bool, e.g. unimodal pixels) where given. Drawn with ``seed``.

    The same pixels serve every channel where enough are well lit in all of them: a frame
    is then read at ``n`` places, not ``n`` per channel (each a cache miss on a fresh frame).
    """
    rng = np.random.default_rng(seed)
    h, w, c = mean.shape
    lit = (mean >= _DIM) & (mean <= _BRIGHT)
    shared = lit.all(axis=2) if usable is None else lit.all(axis=2) & usable
    pix = np.flatnonzero(shared)
    if pix.size >= n:
        pix = np.sort(rng.choice(pix, n, replace=False))
        return [pix * c + ch for ch in range(c)]
    out = []
    for ch in range(c):
        ok = (mean[..., ch] >= _DIM) & (mean[..., ch] <= _BRIGHT)
        if usable is not None:
            ok &= usable
        idx = np.flatnonzero(ok)
        if idx.size < 16:
            raise ValueError(
                f"channel {ch}: only {idx.size} well-lit steady pixels to measure the "
                "illumination on (the background is too dark or too bright)"
            )
        if idx.size > n:
            idx = np.sort(rng.choice(idx, n, replace=False))
        out.append(idx * c + ch)
    return out


def estimate_gain(image: np.ndarray, reference: list[np.ndarray], idx: list[np.ndarray]):
    """Per-channel gain of ``image`` against ``reference`` values at the flat indices
    ``idx`` (per channel, from :func:`steady_pixels`): the median ratio, robust to the
    ball, lamps and moving parts covering some of the samples."""
    flat = image.reshape(-1)
    return np.array(
        [np.median(flat[i].astype(np.float32) / r) for i, r in zip(idx, reference, strict=True)],
        np.float32,
    )


def undo_gain(src: np.ndarray, inverse: np.ndarray, dst: np.ndarray | None = None) -> np.ndarray:
    """``src`` (uint8, channels last) times the diagonal ``inverse`` gain, rounded and
    saturated as ``cv2.transform``, except that a saturated value (255) stays 255: the
    sensor clipped it, so its true value, and with it the gain's effect, is unknown (a lit
    insert clips in most frames; 255 / g would move it out of its fitted state). The C
    kernel's look-up table (:func:`pipeline.vision.kernel.gain_lut`) does the same."""
    out = cv2.transform(src, inverse, dst=dst)
    np.copyto(out, np.uint8(255), where=src == 255)
    return out


def normalise_frames(frames: np.ndarray, n: int = 1024, seed: int = 0) -> np.ndarray:
    """``frames`` (N, H, W, C) uint8 with each frame's GI gain divided out, against the
    per-pixel median frame; returns a new uint8 array."""
    frames = np.asarray(frames)
    n_f, h, w, c = frames.shape
    # The median frame at the sampled values only (a full one would cost a 2.8 GB sort).
    coarse = np.median(frames[:, ::4, ::4], axis=0)
    idx = []
    for sub in steady_pixels(coarse, n=n, seed=seed):
        pix, ch = np.divmod(sub, c)
        row, col = np.divmod(pix, coarse.shape[1])
        idx.append(((row * 4) * w + col * 4) * c + ch)
    flat = frames.reshape(n_f, -1)
    ref = [np.maximum(np.median(flat[:, i].astype(np.float32), axis=0), 1.0) for i in idx]
    # Flicker bands of a rolling shutter out first (none on a global shutter: untouched).
    bands = RowBands.from_frames(frames, seed=seed)
    out = np.empty_like(frames)
    for k, f in enumerate(frames):
        f = bands.prepare(f)
        g = estimate_gain(f, ref, idx)
        undo_gain(f, np.diag(1.0 / g), out[k])
    return out


class GainCompensated:
    """A background model behind a per-frame GI gain correction and shadow labelling.

    ``prepare_frame(image)`` takes out a rolling shutter's flicker bands (the frame it
    returns is the one to read), ``begin_frame(image)`` measures the gain;
    ``foreground(image, region)`` corrects only
    the crop and tests it with the wrapped model. Lamp light adds to the GI rather than
    scaling with it, so values whose background is not one steady colour (lamps, their
    halos) get an interval widened by ``lamp_slack`` of their level, instead of a gap that
    only holds at the fitting GI (the GI gain, relative to the fitting frames', reaches
    ~1.27 in the stages' 2 minutes of play: a lit insert's value then falls ~21% of its
    lamp's part after the gain is divided out). With ``shadows`` a foreground pixel that is
    the background uniformly darkened (every channel's ratio in ``shadow_ratio``, the ratios within
    ``shadow_spread`` of each other; a lit lamp's state with its lamp part scaled by the
    frame's inverse gain, :func:`lamp_darkened`) is labelled 127, as MOG2 labels shadows, and
    step 2's threshold drops it: the ball's shadow is not the ball. ``coarse(stride)`` gives the
    tracker's coarse whole-frame pass the same treatment.
    """

    def __init__(
        self,
        model,
        n: int = 256,
        seed: int = 0,
        lamp_slack: float = 0.3,
        shadows: bool = True,
        shadow_ratio: tuple[float, float] = (0.2, 0.98),
        shadow_spread: float = 0.12,
        max_shift: int = 2,
    ):
        mean = _model_mean(model)
        lower, upper = model.lower.astype(np.float32), model.upper.astype(np.float32)
        if hasattr(model, "mixture"):
            steady = (upper - lower <= _STEADY_WIDTH).all(axis=2)
            if model.gap_lower is not None:
                steady &= ~(model.gap_lower <= model.gap_upper).any(axis=2)
        else:
            # An average's interval is its threshold everywhere: no telling lamps apart;
            # the median of the ratios is robust to them.
            steady = np.ones(model.shape[:2], bool)
        # Samples on a few rows only: a fresh frame is read at n places each frame, and
        # places on the same rows share memory pages (a page miss costs more than a pixel).
        rows = np.zeros(model.shape[:2], bool)
        rows[_SAMPLE_ROWS // 2 :: _SAMPLE_ROWS] = True
        self.idx = steady_pixels(mean, steady & rows, n, seed)
        flat = mean.reshape(-1)
        self.reference = [np.maximum(flat[i], 1.0) for i in self.idx]
        # The same pixels for every channel (steady_pixels' usual answer): one gather of
        # whole pixels and one median along the samples, instead of one per channel.
        c = mean.shape[2]
        pix = self.idx[0] // c
        self._pixels = pix if all(np.array_equal(i // c, pix) for i in self.idx) else None
        if self._pixels is not None:
            self._pixel_ref = np.ascontiguousarray(np.stack(self.reference, axis=1), np.float32)
        if hasattr(model, "mixture"):
            self.model = _IntervalBackground(*_lamp_intervals(model, lamp_slack))
        else:
            # No components to tell a lamp's states apart: widen the whole interval.
            unsteady = ~steady[..., None]
            lo = np.where(unsteady, lower * (1 - lamp_slack), lower)
            hi = np.where(unsteady, upper * (1 + lamp_slack), upper)
            self.model = _IntervalBackground(
                np.clip(np.floor(lo), 0, 255).astype(np.uint8),
                np.clip(np.ceil(hi), 0, 255).astype(np.uint8),
            )
        self.mean = np.ascontiguousarray(mean)
        # A shadow darkens the table in whatever state its lamps are: the references are the
        # darker and the brighter background state per value (the same where one state).
        self.shadow_bounds = shadow_bounds(_state_means(model), shadow_ratio)
        self.shape = model.shape
        self.max_shift = int(max_shift)
        self.shift = (0, 0)
        if self.max_shift:
            near_rows = cv2.dilate(rows.astype(np.uint8), np.ones((5, 1), np.uint8)) > 0
            self._edge_x, self._edge_y, self._edge_ref = _edge_samples(
                mean, steady & near_rows, self.max_shift, n, seed
            )
        self._edges = self._gains = None  # the C kernel's copies of the samples
        self.shadows = shadows
        self.shadow_spread = shadow_spread
        self.shadow_ratio = shadow_ratio
        self._scratch = np.zeros(model.shape, np.uint8)
        self.gain = np.ones(model.shape[2], np.float32)
        self._inverse_gain = np.ones(model.shape[2], np.float32)
        self._diagonal = None
        # The C kernel's copy of the model (None: the numpy path), and the frame's gain as
        # a look-up table of corrected values, which it reads; the lit lamps' shadow test
        # reads the inverse gain itself (updated in place: the kernel holds its address).
        self.compiled = None
        if kernel.COMPILED and model.shape[2] == 3:
            m = self.model
            self.compiled = kernel.CompiledModel(
                m.lower, m.upper, m.gap_lower, m.gap_upper, self.shadow_bounds, shadow_spread,
                _SHADOW_LIT, shadow_ratio, _SHADOW_DARK_SLACK,
            )  # fmt: skip
            if self._pixels is not None:
                self._gains = kernel.GainSamples(self._pixels, self._pixel_ref)
            if self.max_shift:
                self._edges = kernel.EdgeSamples(
                    self._edge_x, self._edge_y, self._edge_ref, self.compiled.lamp_gain
                )  # (the inverse gain, which begin_frame writes there before the shift)
        self._lut = kernel.IDENTITY_LUT
        # Flicker bands under a rolling shutter, measured on the same kind of pixels.
        self.bands = RowBands.from_mean(mean, steady, seed=seed)

    def prepare_frame(self, image: np.ndarray) -> np.ndarray:
        """``image`` with a rolling shutter's flicker bands taken out
        (:mod:`pipeline.vision.flicker`), or ``image`` itself where it has none; the tracker
        calls this before :meth:`begin_frame` and reads the frame it returns."""
        return self.bands.prepare(image)

    def begin_frame(self, image: np.ndarray) -> None:
        """Measure ``image``'s GI gain and camera shake (the tracker calls this once per frame)."""
        if self._gains is not None:
            self.gain, self._lut = self._gains.measure(image)
        elif self._pixels is not None:
            v = np.ascontiguousarray(image).reshape(-1, image.shape[2]).take(self._pixels, axis=0)
            # The upper median (one partition: np.median's overhead is most of its cost).
            k = self._pixels.size // 2
            self.gain = np.partition(v / self._pixel_ref, k, axis=0)[k].astype(np.float32)
        else:
            self.gain = estimate_gain(image, self.reference, self.idx)
        # float32 throughout: the kernel's look-up table is computed from the same values.
        self._inverse_gain = (1.0 / np.maximum(self.gain, 1e-3)).astype(np.float32)
        self._diagonal = None  # (the numpy path's transform, made when it is read)
        if self.compiled is not None:
            self.compiled.lamp_gain[:] = self._inverse_gain
            if self._pixels is None:
                self._lut = kernel.gain_lut(self._inverse_gain)
        self.shift = self._estimate_shift(image) if self.max_shift else (0, 0)

    @property
    def _inverse(self) -> np.ndarray:
        """The frame's inverse gain as the diagonal matrix ``undo_gain`` applies."""
        if self._diagonal is None:
            self._diagonal = np.diag(self._inverse_gain)
        return self._diagonal

    def _estimate_shift(self, image: np.ndarray) -> tuple[int, int]:
        """The whole-pixel shift (dx, dy) of ``image`` against the background: the one that
        best matches the print's edges (where a shift shows), tried only when no shift
        does, since the camera is still most of the time."""
        h, w, c = image.shape
        inv = self._inverse_gain

        def cost(dx: int, dy: int) -> float:
            if self._edges is not None:
                return self._edges.cost(image, (dx, dy))
            idx = (self._edge_y + dy) * w + (self._edge_x + dx)
            v = image.reshape(-1, c)[idx].astype(np.float32) @ inv / c
            # The mean, not the median: a shift along an edge changes nothing there, so
            # under a shake half the edge samples can still match.
            return float(np.mean(np.abs(v - self._edge_ref)))

        still = cost(0, 0)
        if still <= _STILL_COST:
            return (0, 0)
        s = self.max_shift
        best = min((cost(dx, dy), (dx, dy)) for dx in range(-s, s + 1) for dy in range(-s, s + 1))
        return best[1] if best[0] < still else (0, 0)

    def sampler(self, xs: np.ndarray, ys: np.ndarray) -> _Samples:
        """The foreground test of just the pixels (``xs``, ``ys``) (a flipper's zone), GI
        and shake taken out as :meth:`foreground` does, without shadow labels."""
        if self.compiled is not None:
            return _CompiledSamples(self, self.compiled.samples(xs, ys))
        return _Samples(self, self.model.sampler(xs, ys))

    def corrected(self, image: np.ndarray, region: Region | None) -> np.ndarray:
        """A full-size image whose ``region`` holds ``image``'s pixels with the gain undone
        and the shake taken out (pixel (x, y) of the region is image (x + dx, y + dy));
        outside the region: stale."""
        r = clip_region(region, image.shape)
        dst = crop(self._scratch, r)
        if dst.size:
            dx, dy = self.shift
            if dx or dy:
                src = _shifted_crop(image, r, dx, dy)
            else:
                src = crop(image, r)
            undo_gain(src, self._inverse, dst)
        return self._scratch

    def foreground(
        self, image: np.ndarray, region: Region | None = None, shadows: bool = True
    ) -> np.ndarray:
        """0 background, 255 foreground, 127 shadow (unless ``shadows`` is False: the
        shadow test is most of the cost, and a flipper zone's test does not need it),
        inside ``region``."""
        if self.compiled is not None:
            r = clip_region(region, image.shape)
            return self.compiled.foreground(image, r, 1, self.shift, self._lut,
                                            self.shadows and shadows)  # fmt: skip
        fixed = self.corrected(image, region)
        fg = self.model.foreground(fixed, region)
        if self.shadows and shadows:
            r = clip_region(region, image.shape)
            label_shadows(fg, fixed, self.shadow_bounds, self.shadow_spread, (r[0], r[1]),
                          self.shadow_ratio, inverse_gain=self._inverse_gain)  # fmt: skip
        return fg

    def binary(self, image, region, level: int, vote: int, masks) -> np.ndarray | None:
        """Steps 1-3 in ``region`` in one pass (None without the C kernel): the foreground
        (with shadows) above ``level``, ``vote`` of its 3x3 too, inside every full-frame mask
        of ``masks``."""
        if self.compiled is None:
            return None
        r = clip_region(region, image.shape)
        return self.compiled.binary(image, r, 1, self.shift, self._lut, self.shadows, level,
                                    vote, masks)  # fmt: skip

    def coarse(self, stride: int) -> _CoarseGain:
        """The same test at every ``stride``-th pixel (the tracker's strided passes)."""
        bounds = strided_bounds(self.shadow_bounds, stride)
        compiled = None if self.compiled is None else self.compiled.coarse(stride)
        return _CoarseGain(self, self.model.coarse(stride).model, bounds, stride, compiled)


class _Samples:
    """:meth:`GainCompensated.sampler`'s test: 0 / 255 per pixel."""

    def __init__(self, parent: GainCompensated, pixels: PixelSamples):
        self.parent, self.pixels = parent, pixels

    def foreground(self, image: np.ndarray) -> np.ndarray:
        p = self.parent
        return self.pixels.test(undo_gain(self.pixels.read(image, p.shift), p._inverse))


class _CompiledSamples:
    """:class:`_Samples`' test in the C kernel."""

    def __init__(self, parent: GainCompensated, model: kernel.CompiledModel):
        self.parent, self.model = parent, model

    def foreground(self, image: np.ndarray) -> np.ndarray:
        return self.model.test_pixels(image, self.parent.shift, self.parent._lut)


def _edge_samples(mean: np.ndarray, steady: np.ndarray, margin: int, n: int, seed: int):
    """(x, y, grey reference) of up to ``n`` steady pixels on the print's strongest edges,
    at least ``margin`` px inside the frame: where a shake of the camera shows most."""
    grey = mean.mean(axis=2).astype(np.float32)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    ok = steady.copy()
    m = margin + 1
    ok[:m], ok[-m:], ok[:, :m], ok[:, -m:] = False, False, False, False
    ys, xs = np.nonzero(ok & (mag >= np.percentile(mag[ok], 95)))
    if xs.size > n:
        pick = np.random.default_rng(seed).choice(xs.size, n, replace=False)
        xs, ys = xs[pick], ys[pick]
    return xs, ys, grey[ys, xs]


def _shifted_crop(image: np.ndarray, region: Region, dx: int, dy: int) -> np.ndarray:
    """The ``region`` crop of ``image`` moved by (dx, dy), edge pixels repeated off the frame."""
    h, w = image.shape[:2]
    x, y, rw, rh = region
    x0, y0, x1, y1 = x + dx, y + dy, x + dx + rw, y + dy + rh
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    out = image[cy0:cy1, cx0:cx1]
    if (cx0, cy0, cx1, cy1) != (x0, y0, x1, y1):
        out = cv2.copyMakeBorder(
            np.ascontiguousarray(out), cy0 - y0, y1 - cy1, cx0 - x0, x1 - cx1, cv2.BORDER_REPLICATE
        )
    return out


def _lamp_intervals(gmm, slack: float):
    """``gmm``'s background intervals (lower, upper, gap_lower, gap_upper), uint8, with the
    brighter component of every two-state value widened by ``slack`` of the distance between
    the states: a lamp's light adds to the GI instead of scaling with it, so after the GI
    is divided out its lit state moves by up to that fraction of the lamp's brightness."""
    m = gmm.mixture
    k = gmm.k_sigma
    widen = slack * np.abs(m.mean[1] - m.mean[0])
    a_lit = m.mean[0] > m.mean[1]
    lo_a, hi_a = m.mean[0] - k * m.sigma[0], m.mean[0] + k * m.sigma[0]
    lo_b, hi_b = m.mean[1] - k * m.sigma[1], m.mean[1] + k * m.sigma[1]
    lo_a, hi_a = _integer_interval(
        np.where(a_lit, lo_a - widen, lo_a), np.where(a_lit, hi_a + widen, hi_a)
    )
    lo_b, hi_b = _integer_interval(
        np.where(a_lit, lo_b, lo_b - widen), np.where(a_lit, hi_b, hi_b + widen)
    )
    second = m.weight[0] < gmm.background_ratio
    return tuple(a.astype(np.uint8) for a in _two_state_intervals(lo_a, hi_a, lo_b, hi_b, second))


def _state_means(model) -> list[np.ndarray]:
    """The background colours a shadow can darken, (H, W, C) float32 each: a GMM's darker
    and brighter background component per value (a lamp off and on; one array where no
    value has two), else the model's mean."""
    mean = np.ascontiguousarray(_model_mean(model))
    m = getattr(model, "mixture", None)
    if m is None:
        return [mean]
    # Two states a few grey levels apart are one colour's noise split in two, not a lamp:
    # testing a shadow against both would cost a second pass nearly everywhere.
    second = (m.weight[0] < model.background_ratio) & (np.abs(m.mean[1] - m.mean[0]) > _STATE_GAP)
    if not second.any():
        return [mean]
    other = np.where(second, m.mean[1], m.mean[0]).astype(np.float32)
    return [np.ascontiguousarray(np.minimum(mean, other)),
            np.ascontiguousarray(np.maximum(mean, other))]  # fmt: skip


def shadow_bounds(mean, ratio: tuple[float, float] = (0.2, 0.98)) -> list[tuple]:
    """The shadow test's references: per reference colour in ``mean`` (an (H, W, C) array,
    or a list of them: a lamp's states, unlit first), (reference uint8, lower uint8, upper
    uint8, extent).

    For the first, lower..upper is the interval per pixel and channel that a shadow over it
    falls in, ``ratio`` times the reference in each well-lit channel and no brighter than it
    (plus slack) in a dark one, whose ratio is noise. A pixel without a well-lit channel
    (the black of a fiducial or of the print) is a shadow wherever it is no brighter: a
    shadow takes a few grey levels off it, past its narrow interval, and the ball's own
    parts there are its rim, which the shadow test takes from the table elsewhere too (an
    empty interval there left the ball's shadow over a marker's black glued to the ball,
    9-11 px off). For integer values this is exactly the ratio test,
    precomputed once: the shadow test of a crop is then one ``cv2.inRange``, and only the
    pixels that pass it need their ratios compared.

    A further state (a lamp lit) has no fixed interval (lower and upper are None): its lamp
    part, the difference from the first, does not scale with the GI as the table does, so
    :func:`label_shadows` scales it by the frame's inverse gain first (:func:`lamp_darkened`).
    Its extent is the summed-area table of the pixels where it differs from the first, so a
    crop with none of them skips it in O(1); the first's extent is None."""
    refs = mean if isinstance(mean, list | tuple) else [mean]
    m = np.asarray(refs[0], np.float32)
    lit = m >= _SHADOW_LIT
    lo = np.where(lit, np.ceil(ratio[0] * m), 0.0)
    hi = np.where(lit, np.floor(ratio[1] * m), np.floor(m + _SHADOW_DARK_SLACK))
    lo8 = np.clip(lo, 0, 255).astype(np.uint8)
    hi8 = np.clip(hi, 0, 255).astype(np.uint8)
    # uint8 references: a quarter of the bytes to read per pixel; the rounding moves a ratio
    # by at most 2% (0.5 of a well-lit channel's >= 25 grey levels).
    return _with_extents([(_to_uint8(m), lo8, hi8)] + [(_to_uint8(r),) for r in refs[1:]])


def _to_uint8(a) -> np.ndarray:
    return np.clip(np.rint(np.asarray(a, np.float32)), 0, 255).astype(np.uint8)


def _with_extents(bounds: list[tuple]) -> list[tuple]:
    """``bounds`` entries (reference, lower, upper) for the first state and (reference,)
    for further ones, as :func:`shadow_bounds` returns them (with their extents)."""
    first = bounds[0][0]
    out = [(*bounds[0][:3], None)]
    for m, *_ in bounds[1:]:
        differs = (m != first).any(axis=-1)
        sat = np.zeros((differs.shape[0] + 1, differs.shape[1] + 1), np.int32)
        np.cumsum(np.cumsum(differs, axis=0, dtype=np.int32), axis=1, out=sat[1:, 1:])
        out.append((m, None, None, sat))
    return out


def strided_bounds(bounds: list[tuple], stride: int) -> list[tuple]:
    """:func:`shadow_bounds`' list read at every ``stride``-th pixel."""
    s = np.s_[::stride, ::stride]
    first = tuple(np.ascontiguousarray(a[s]) for a in bounds[0][:3])
    return _with_extents([first] + [(np.ascontiguousarray(b[0][s]),) for b in bounds[1:]])


def label_shadows(
    fg: np.ndarray,
    image: np.ndarray,
    bounds,
    spread: float = 0.12,
    origin: tuple[int, int] = (0, 0),
    ratio: tuple[float, float] = (0.2, 0.98),
    image_origin: tuple[int, int] | None = None,
    inverse_gain: np.ndarray | None = None,
) -> np.ndarray:
    """Relabel 127 the foreground pixels of ``fg`` (in place) where ``image`` is a reference
    uniformly darkened: each well-lit channel's ratio in ``ratio``, all within ``spread`` of
    each other, and no dark channel brighter than its reference.

    ``bounds`` is :func:`shadow_bounds`' list, or the reference colours to compute it from
    (an (H, W, C) array or a list of them, a lamp's states, unlit first: darkened like any
    one counts). ``image`` has the frame's GI gain divided out; ``inverse_gain`` (C,) is
    that division (default 1), which a lit state's lamp part did not need
    (:func:`lamp_darkened`). The references may be whole frames of which ``fg`` is the crop
    at ``origin`` (x, y); ``image`` too, with ``fg`` at ``image_origin`` in it (default:
    ``origin``).

    The first state's ratio test runs on the whole crop (one ``cv2.inRange``) or, where
    under one pixel in ``_SPARSE_SHADOWS`` is foreground (a whole table after its noise is
    voted away), on the foreground pixels alone; the spread only where the ratios pass (the
    shadow and the ball's rim, not its bright core). Both give the same labels. A lit state
    is tested at the pixels left where it differs from the first."""
    if not (isinstance(bounds, list) and bounds and isinstance(bounds[0], tuple)):
        bounds = shadow_bounds(bounds, ratio)
    if not fg.flags.c_contiguous:  # labelled through its flat view below
        raise ValueError("label_shadows needs a C-contiguous fg (np.ascontiguousarray)")
    h, w = fg.shape[:2]
    x, y = origin
    io = origin if image_origin is None else image_origin
    todo = cv2.compare(fg, 255, cv2.CMP_EQ)
    ref, lo, hi, _ = bounds[0]
    if cv2.countNonZero(todo) * _SPARSE_SHADOWS < todo.size:
        pts = cv2.findNonZero(todo)
        if pts is None:
            return fg
        xy = pts.reshape(-1, 2)
        v = _gather(image, xy, io)
        sel = _within(v, _gather(lo, xy, origin), _gather(hi, xy, origin))
        xy, v = xy[sel], v[sel]
    else:
        region = (x, y, w, h)
        cand = cv2.inRange(crop(image, (io[0], io[1], w, h)), crop(lo, region), crop(hi, region))
        found = cv2.findNonZero(cv2.bitwise_and(cand, todo, dst=cand))
        xy = np.zeros((0, 2), np.int32) if found is None else found.reshape(-1, 2)
        v = _gather(image, xy, io)
    if len(xy):
        uniform = _uniform(v, _gather(ref, xy, origin), spread)
        at = (xy[:, 1] * w + xy[:, 0])[uniform]  # fg is a contiguous crop
        fg.reshape(-1)[at] = 127
        todo.reshape(-1)[at] = 0
    gain = np.ones(image.shape[2], np.float32) if inverse_gain is None else inverse_gain
    for second, _, _, extent in bounds[1:]:
        inside = extent[y + h, x + w] - extent[y, x + w] - extent[y + h, x] + extent[y, x]
        if inside == 0:
            continue  # no pixel of the crop has this second background state
        pts = cv2.findNonZero(todo)
        if pts is None:
            break
        xy = pts.reshape(-1, 2)
        r1, r2 = _gather(ref, xy, origin), _gather(second, xy, origin)
        differs = (r1 != r2).any(axis=1)
        xy, r1, r2 = xy[differs], r1[differs], r2[differs]
        dark = lamp_darkened(_gather(image, xy, io), r1, r2, gain, ratio, spread)
        at = (xy[:, 1] * w + xy[:, 0])[dark]
        fg.reshape(-1)[at] = 127
        todo.reshape(-1)[at] = 0
    return fg


def lamp_darkened(
    v: np.ndarray,
    unlit: np.ndarray,
    lit: np.ndarray,
    inverse_gain: np.ndarray,
    ratio: tuple[float, float] = (0.2, 0.98),
    spread: float = 0.12,
) -> np.ndarray:
    """Per row of ``v`` (N, C uint8, the GI gain divided out): whether it is a lit lamp's
    background uniformly darkened (:func:`label_shadows`' test), the lamp's state being its
    ``unlit`` colour plus its lamp part ``lit - unlit`` (N, C uint8 each) times
    ``inverse_gain``.

    A lamp is its own light: its part of the value stays as the GI changes, so dividing the
    GI gain out of the frame scales it by the inverse gain, and a shadow over it, tested
    against the lit state as fitted, reads as coloured (the GI gain reaches [1.22, 0.97,
    0.83] in the stages' play: the ratios of one shadow spread 0.72-0.90, against the test's
    0.12). In float32, operation by operation as the C kernel does it."""
    g = np.asarray(inverse_gain, np.float32)
    u = unlit.astype(np.float32)
    lo_r, hi_r, slack = np.float32(ratio[0]), np.float32(ratio[1]), np.float32(_SHADOW_DARK_SLACK)
    ok = np.ones(len(v), bool)
    top = np.zeros(len(v), np.float32)
    low = np.full(len(v), np.inf, np.float32)
    for c in range(v.shape[1]):  # column by column, as _uniform
        e = u[:, c] + (lit[:, c].astype(np.float32) - u[:, c]) * g[c]
        x = v[:, c].astype(np.float32)
        on = e >= np.float32(_SHADOW_LIT)
        ok &= np.where(on, (x >= lo_r * e) & (x <= hi_r * e), x <= e + slack)
        q = x / np.where(on, e, np.float32(1.0))
        top = np.where(on, np.maximum(top, q), top)
        low = np.where(on, np.minimum(low, q), low)
    return ok & (top - low <= spread)  # (no lit channel: -inf, a dark pixel darkened)


def _gather(a: np.ndarray, pts: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
    """``a`` (H, W, C) at the points ``pts`` (N, 2: x, y) of a crop at ``origin`` in it, (N, C):
    a gather of rows by flat index, far cheaper than 2-D fancy indexing of (H, W, C) views."""
    flat = (pts[:, 1] + origin[1]) * a.shape[1] + (pts[:, 0] + origin[0])
    return np.ascontiguousarray(a).reshape(-1, a.shape[2]).take(flat, axis=0)


def _within(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per row of ``v`` (N, C): every channel in [lo, hi] (column by column, see _uniform)."""
    ok = (v[:, 0] >= lo[:, 0]) & (v[:, 0] <= hi[:, 0])
    for c in range(1, v.shape[1]):
        ok &= (v[:, c] >= lo[:, c]) & (v[:, c] <= hi[:, c])
    return ok


def _uniform(v: np.ndarray, m: np.ndarray, spread: float) -> np.ndarray:
    """Per row of ``v`` (N, C): whether the ratios to ``m`` of its well-lit channels lie
    within ``spread`` of each other. (Column by column: numpy reduces a short last axis
    eight times slower than it compares whole columns.)"""
    q = v * _RECIPROCAL[m]  # float32 from uint8; the C kernel's very operations
    lit = m >= _SHADOW_LIT
    top = np.where(lit, q, np.float32(0.0))  # a dark channel is never the largest ratio...
    low = np.where(lit, q, np.float32(np.inf))  # ...nor the smallest
    hi, lo = top[:, 0], low[:, 0]
    for c in range(1, v.shape[1]):
        hi, lo = np.maximum(hi, top[:, c]), np.minimum(lo, low[:, c])
    return hi - lo <= spread


class _CoarseGain:
    """``GainCompensated`` read at every ``stride``-th pixel: a whole strided frame
    (:meth:`foreground`, the tracker's coarse whole-frame pass) or a crop of the full frame
    (:meth:`region_foreground`, its strided search square), in numpy; with the C kernel,
    :meth:`acquire` and :meth:`binary` give those passes through step 3 in one call."""

    def __init__(self, parent: GainCompensated, coarse_model, bounds: list, stride: int,
                 compiled: kernel.CompiledModel | None = None):  # fmt: skip
        self.parent, self.model, self.bounds, self.stride = parent, coarse_model, bounds, stride
        self.compiled = compiled

    def region_foreground(self, image: np.ndarray, region: Region) -> np.ndarray | None:
        """0 / 127 shadow / 255 at the pixels (x + i s, y + j s) of ``region`` = (x, y, w, h)
        of the full frame ``image``, x and y multiples of the stride (shake taken out, as
        :meth:`GainCompensated.foreground`); None when the shake moves it off the frame."""
        p = self.parent
        x, y, w, h = region
        dx, dy = p.shift
        ih, iw = image.shape[:2]
        if x + dx < 0 or y + dy < 0 or x + w + dx > iw or y + h + dy > ih:
            return None
        src, rows, cols = grid_crop(image, region, self.stride, p.shift)
        fixed = undo_gain(src, p._inverse)
        fg = self.model.test_crop(fixed, rows, cols)
        if p.shadows:
            label_shadows(fg, fixed, self.bounds, p.shadow_spread, (cols.start, rows.start),
                          p.shadow_ratio, (0, 0), p._inverse_gain)  # fmt: skip
        return fg

    def binary(self, image, region: Region, level: int, vote: int, masks) -> np.ndarray | None:
        """:meth:`GainCompensated.binary` at every ``stride``-th pixel of ``region`` (on the
        stride grid), the masks full-frame; None without the C kernel."""
        if self.compiled is None:
            return None
        p = self.parent
        return self.compiled.binary(image, region, self.stride, p.shift, p._lut, p.shadows,
                                    level, vote, masks)  # fmt: skip

    def acquire(self, image: np.ndarray, level: int, vote: int, masks) -> np.ndarray | None:
        """Step 9b's whole-frame pass (the full frame ``image`` read at the stride, no
        shift) in one C call: :meth:`foreground`, then steps 2 and 3 as :meth:`binary`;
        None without the C kernel."""
        if self.compiled is None:
            return None
        p = self.parent
        return self.compiled.acquire(image, self.stride, p._lut, p.shadows, level, vote, masks)

    def foreground(self, image: np.ndarray, region: Region | None = None) -> np.ndarray:
        p = self.parent
        out = undo_gain(image, p._inverse)
        fg = self.model.foreground(out, region)
        if p.shadows:
            # The whole table: first drop the isolated pixels (sensor noise, ~4% of them at
            # 2.5 sigma) as step 2's 3x3 vote would, so only objects and shadows are tested.
            fg = cv2.medianBlur(fg, 3)
            label_shadows(fg, out, self.bounds, p.shadow_spread, ratio=p.shadow_ratio,
                          inverse_gain=p._inverse_gain)  # fmt: skip
        return fg


def _model_mean(model) -> np.ndarray:
    """The background's reference colour (H, W, C) of a GMM or an averaging model."""
    mean = getattr(model, "mean", None)
    if mean is None:
        raise TypeError(f"{type(model).__name__} has no mean background to measure GI against")
    return np.asarray(mean, np.float32)
