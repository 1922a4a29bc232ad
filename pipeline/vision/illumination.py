"""General-illumination (GI) compensation for the fixed background models.

A commercial machine's GI changes colour during play (thesis 4.2.2: "frequent lighting and
colour changes"); the synthetic camera drifts each channel's gain by up to ~12% over
seconds. A background model fitted once, as the thesis' is, then calls most of the table
foreground. GI acts on the playfield as a per-channel gain, so it is measured on each frame
as the median ratio of a few thousand steady pixels to the model's mean, and divided out
before the background test: a crop costs one ``cv2.transform`` of its own pixels.

The same estimate normalises the N training frames to a common GI before the model is
fitted (:func:`normalise_frames`), so that the model's spread is the table's, not the GI's.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.vision.background import (
    _integer_interval,
    _IntervalBackground,
    _two_state_intervals,
)
from pipeline.vision.steps import Region, clip_region, crop

# Pixels darker than this carry too little signal for a ratio; brighter ones may clip.
_DIM, _BRIGHT = 40.0, 225.0
# A background interval this narrow (grey levels) is sensor noise around one steady colour.
_STEADY_WIDTH = 30
# Shadow test: channels darker than this carry no usable ratio; they must only not brighten.
_SHADOW_LIT, _SHADOW_DARK_SLACK = 25.0, 8.0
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
    ``usable`` (H, W bool, e.g. unimodal pixels) where given. Drawn with ``seed``."""
    rng = np.random.default_rng(seed)
    h, w, c = mean.shape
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
    out = np.empty_like(frames)
    for k, f in enumerate(frames):
        g = estimate_gain(f, ref, idx)
        cv2.transform(f, np.diag(1.0 / g), dst=out[k])
    return out


class GainCompensated:
    """A background model behind a per-frame GI gain correction and shadow labelling.

    ``begin_frame(image)`` measures the gain; ``foreground(image, region)`` corrects only
    the crop and tests it with the wrapped model. Lamp light adds to the GI rather than
    scaling with it, so values whose background is not one steady colour (lamps, their
    halos) get an interval widened by ``lamp_slack`` of their level, instead of a gap that
    only holds at the fitting GI. With ``shadows`` a foreground pixel that is the background
    uniformly darkened (every channel's ratio in ``shadow_ratio``, the ratios within
    ``shadow_spread`` of each other) is labelled 127, as MOG2 labels shadows, and step 2's
    threshold drops it: the ball's shadow is not the ball. ``coarse(stride)`` gives the
    tracker's coarse whole-frame pass the same treatment.
    """

    def __init__(
        self,
        model,
        n: int = 1024,
        seed: int = 0,
        lamp_slack: float = 0.2,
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
        self.idx = steady_pixels(mean, steady, n, seed)
        flat = mean.reshape(-1)
        self.reference = [np.maximum(flat[i], 1.0) for i in self.idx]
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
        self.shadow_refs = _state_means(model)
        self.shape = model.shape
        self.max_shift = int(max_shift)
        self.shift = (0, 0)
        if self.max_shift:
            self._edge_x, self._edge_y, self._edge_ref = _edge_samples(
                mean, steady, self.max_shift, n, seed
            )
        self.shadows = shadows
        self.shadow_ratio = shadow_ratio
        self.shadow_spread = shadow_spread
        self._scratch = np.zeros(model.shape, np.uint8)
        self.gain = np.ones(model.shape[2], np.float32)
        self._inverse = np.eye(model.shape[2], dtype=np.float32)

    def begin_frame(self, image: np.ndarray) -> None:
        """Measure ``image``'s GI gain and camera shake (the tracker calls this once per frame)."""
        self.gain = estimate_gain(image, self.reference, self.idx)
        self._inverse = np.diag(1.0 / np.maximum(self.gain, 1e-3)).astype(np.float32)
        self.shift = self._estimate_shift(image) if self.max_shift else (0, 0)

    def _estimate_shift(self, image: np.ndarray) -> tuple[int, int]:
        """The whole-pixel shift (dx, dy) of ``image`` against the background: the one that
        best matches the print's edges (where a shift shows), tried only when no shift
        does, since the camera is still most of the time."""
        h, w, c = image.shape
        inv = (1.0 / np.maximum(self.gain, 1e-3)).astype(np.float32)

        def cost(dx: int, dy: int) -> float:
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
            cv2.transform(src, self._inverse, dst=dst)
        return self._scratch

    def foreground(
        self, image: np.ndarray, region: Region | None = None, shadows: bool = True
    ) -> np.ndarray:
        """0 background, 255 foreground, 127 shadow (unless ``shadows`` is False: the
        shadow test is most of the cost, and a flipper zone's test does not need it),
        inside ``region``."""
        fixed = self.corrected(image, region)
        fg = self.model.foreground(fixed, region)
        if self.shadows and shadows:
            r = clip_region(region, image.shape)
            label_shadows(fg, fixed, self.shadow_refs, self.shadow_ratio, self.shadow_spread,
                          origin=(r[0], r[1]))  # fmt: skip
        return fg

    def coarse(self, stride: int) -> _CoarseGain:
        from pipeline.vision.tracker import _Coarse

        s = np.s_[::stride, ::stride]
        refs = [np.ascontiguousarray(m[s]) for m in self.shadow_refs]
        return _CoarseGain(self, _Coarse(self.model, stride).model, refs)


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
    second = m.weight[0] < model.background_ratio
    if not second.any():
        return [mean]
    other = np.where(second, m.mean[1], m.mean[0]).astype(np.float32)
    return [np.ascontiguousarray(np.minimum(mean, other)),
            np.ascontiguousarray(np.maximum(mean, other))]  # fmt: skip


def label_shadows(
    fg: np.ndarray,
    image: np.ndarray,
    mean,
    ratio: tuple[float, float] = (0.2, 0.98),
    spread: float = 0.12,
    origin: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Relabel 127 the foreground pixels of ``fg`` (in place) where ``image`` is ``mean``
    uniformly darkened: each well-lit channel's ratio in ``ratio``, all within ``spread``
    of each other, and no dark channel (whose ratio is noise) brighter than its mean.

    ``mean`` may be a list of references (a lamp's states): darkened like any one counts.
    ``image`` and the references may be whole frames of which ``fg`` is the crop at
    ``origin`` (x, y): only ``fg``'s foreground pixels are then read from them."""
    refs = mean if isinstance(mean, list | tuple) else [mean]
    pts = cv2.findNonZero(cv2.compare(fg, 255, cv2.CMP_EQ))
    if pts is None:
        return fg
    pts = pts.reshape(-1, 2)
    xs, ys = pts[:, 0], pts[:, 1]
    c = image.shape[2]
    # Flat pixel indices into the whole arrays: a gather of rows, far cheaper than 2-D
    # fancy indexing of (H, W, C) views.
    idx = (ys + origin[1]) * image.shape[1] + (xs + origin[0])
    v = np.ascontiguousarray(image).reshape(-1, c).take(idx, axis=0).astype(np.float32)
    shadow = np.zeros(idx.size, bool)
    for ref in refs:
        todo = np.flatnonzero(~shadow)
        if todo.size == 0:
            break
        m = np.ascontiguousarray(ref).reshape(-1, c).take(idx[todo], axis=0)
        shadow[todo] = _is_shadow(v[todo], m, ratio, spread)
    fg[ys[shadow], xs[shadow]] = 127
    return fg


def _is_shadow(v: np.ndarray, m: np.ndarray, ratio, spread) -> np.ndarray:
    """Per row of ``v`` (N, C) float32: whether it is ``m`` (N, C) uniformly darkened."""
    n = v.shape[0]
    # Channel by channel on 1-D columns: numpy reduces (n, 3) arrays along axis 1 slowly.
    shadow = np.ones(n, bool)
    any_lit = np.zeros(n, bool)
    hi = np.full(n, -np.inf, np.float32)
    lo = np.full(n, np.inf, np.float32)
    for c in range(v.shape[1]):
        vc, mc = v[:, c], m[:, c]
        lit = mc >= _SHADOW_LIT
        q = vc / np.maximum(mc, 1.0)
        shadow &= np.where(lit, (q >= ratio[0]) & (q <= ratio[1]), vc <= mc + _SHADOW_DARK_SLACK)
        any_lit |= lit
        hi = np.where(lit, np.maximum(hi, q), hi)
        lo = np.where(lit, np.minimum(lo, q), lo)
    return shadow & any_lit & (hi - lo <= spread)


class _CoarseGain:
    def __init__(self, parent: GainCompensated, coarse_model, refs: list[np.ndarray]):
        self.parent, self.model, self.refs = parent, coarse_model, refs

    def foreground(self, image: np.ndarray, region: Region | None = None) -> np.ndarray:
        p = self.parent
        out = cv2.transform(image, p._inverse)
        fg = self.model.foreground(out, region)
        if p.shadows:
            label_shadows(fg, out, self.refs, p.shadow_ratio, p.shadow_spread)
        return fg


def _model_mean(model) -> np.ndarray:
    """The background's reference colour (H, W, C) of a GMM or an averaging model."""
    mean = getattr(model, "mean", None)
    if mean is None:
        raise TypeError(f"{type(model).__name__} has no mean background to measure GI against")
    return np.asarray(mean, np.float32)
