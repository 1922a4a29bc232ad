"""Mains flicker under a rolling shutter: the GI gain of each band of rows.

Incandescent and many LED GI lamps flicker at twice the mains frequency (100 or 120 Hz). A
global-shutter camera sees that as one gain per frame, which the GI compensation divides
out (:mod:`pipeline.vision.illumination`). A phone's rolling shutter exposes the rows one
after another over most of a 10 ms flicker cycle, so one frame holds bright and dark bands
of rows; one gain per frame leaves them, and the background test calls whole bands
foreground (on the realistic synthetic camera: 14 of 25 empty frames with a false ball).

:class:`RowBands` measures, on each frame, the median brightness ratio against the
background of a few steady pixels in every band of :data:`BAND_ROWS` rows, relative to the
whole frame's; where the bands differ by more than ``threshold`` it divides each band's
ratio out of its rows (:meth:`RowBands.deband`), before the per-frame gain is measured on
what is left. It needs no lamp layout: only pixels that are one steady colour in the
background. Where no band differs (a global shutter, steady light) the frame is handed on
as it is, so that the cost is a few hundred pixel reads.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Rows per band: ~0.25 ms of a phone's readout at 1080p, under 3% of a 100 Hz cycle.
BAND_ROWS = 32
#: Bands that differ from the frame by more than this are taken out: at a phone's 1/60 s
#: exposure a 15% flicker leaves bands of +-2.5% (measured: 3-4% here); steady light and
#: sensor noise move 24 pixels' median by at most ~1.9% (measured on the synthetic camera).
THRESHOLD = 0.025
# Well-lit values only: a ratio of a dark value is noise, a bright one may clip.
_DIM, _BRIGHT = 40.0, 225.0
# Rows debanded at one ratio (interpolated between the bands' centres).
_DEBAND_ROWS = 8
# Over the fitting frames, a steady pixel's 10-90% range is at most this x its median.
_STEADY_SPREAD = 0.35
# A band with fewer candidate pixels takes its ratio from its neighbours.
_MIN_CANDIDATES = 8


class RowBands:
    """Per-band GI ratios of frames against a background (see the module doc).

    ``pix`` (n_bands, k) are flat pixel indices (row * W + col), ``k`` per band (``valid``:
    the bands that have their own), ``ref`` (n_bands, k, C) their background colour."""

    def __init__(self, shape, pix: np.ndarray, ref: np.ndarray, valid: np.ndarray,
                 threshold: float = THRESHOLD):  # fmt: skip
        self.shape = tuple(shape[:2])
        self.pix, self.ref, self.valid = pix, np.maximum(ref, 1.0).astype(np.float32), valid
        self._flat = np.ascontiguousarray(pix.reshape(-1))
        self._inverse_ref = (1.0 / self.ref).astype(np.float32)
        self.threshold = float(threshold)
        # Too few bands with well-lit pixels (a small or dark image) to tell bands apart:
        # frames are handed on as they are.
        self.enabled = int(valid.sum()) >= 3
        h = self.shape[0]
        self.n_bands = pix.shape[0]
        self._centres = (np.arange(self.n_bands) + 0.5) * BAND_ROWS
        self._rows = [
            slice(b * BAND_ROWS, min(h, (b + 1) * BAND_ROWS)) for b in range(self.n_bands)
        ]

    @classmethod
    def from_mean(cls, mean: np.ndarray, usable: np.ndarray | None = None, k: int = 24,
                  seed: int = 0, threshold: float = THRESHOLD) -> RowBands:  # fmt: skip
        """Bands over a background whose mean colour is ``mean`` (H, W, C): ``k`` pixels a
        band, well lit in every channel and ``usable`` (H, W bool: one steady colour) where
        given, drawn with ``seed``."""
        h, w = mean.shape[:2]
        ok = ((mean >= _DIM) & (mean <= _BRIGHT)).all(axis=2)
        if usable is not None:
            ok &= usable
        pix, valid = _draw(ok, k, seed, run=8)
        ref = mean.reshape(h * w, -1)[pix]
        return cls((h, w), pix, ref, valid, threshold)

    @classmethod
    def from_frames(cls, frames: np.ndarray, k: int = 24, seed: int = 0,
                    threshold: float = THRESHOLD) -> RowBands:  # fmt: skip
        """Bands over the per-pixel median of ``frames`` (N, H, W, C) uint8, the median read
        at every 4th pixel only (a whole median frame would cost a sort of every value)."""
        n, h, w, c = frames.shape
        sub = frames[:, ::4, ::4]
        coarse = np.median(sub, axis=0)
        ok = ((coarse >= _DIM) & (coarse <= _BRIGHT)).all(axis=2)
        # Steady: not a lamp that blinks or a part that moves (their values jump by far
        # more than the flicker's +-15%).
        lo, hi = np.percentile(sub, [10, 90], axis=0)
        ok &= ((hi - lo) <= _STEADY_SPREAD * np.maximum(coarse, 1.0)).all(axis=2)
        full = np.zeros((h, w), bool)
        full[::4, ::4] = ok
        pix, valid = _draw(full, k, seed)
        values = frames.reshape(n, h * w, c)[:, pix.reshape(-1)].astype(np.float32)
        ref = np.median(values, axis=0).reshape(*pix.shape, c)
        return cls((h, w), pix, ref, valid, threshold)

    def measure(self, image: np.ndarray) -> np.ndarray | None:
        """Each band's GI ratio relative to the whole frame's (n_bands,), or None where no
        band differs from the frame by more than ``threshold`` (no flicker to take out)."""
        c = image.shape[2]
        v = image.reshape(-1, c).take(self._flat, axis=0).reshape(self.ref.shape)
        q = v * self._inverse_ref
        # Means first, a few microseconds: a frame whose bands' means agree has no bands
        # (flicker moves every pixel of a band), and most frames are such.
        nb = self.pix.shape[0]
        sums = q.sum(axis=1)  # (bands, C)
        band = (sums / np.maximum(sums.sum(axis=0), 1e-3)).sum(axis=1)
        if float(np.abs(band * np.float32(nb / band.sum()) - 1).max()) <= self.threshold:
            return None
        # The frame's GI gain per channel out first: a GI colour change moves a band's
        # ratio by the colours in it, which is not flicker.
        g = np.median(q.reshape(-1, c), axis=0)
        med = np.median((q / np.maximum(g, 1e-3)).mean(axis=2), axis=1)
        if not self.valid.all():
            med = np.interp(self._centres, self._centres[self.valid], med[self.valid])
        # A band where the ball, a lamp or a hand covers many samples: its neighbours say.
        padded = np.concatenate([med[:1], med, med[-1:]])
        smooth = np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
        rel = smooth / max(float(np.median(smooth)), 1e-6)
        if float(np.max(np.abs(rel - 1.0))) <= self.threshold:
            return None
        return rel.astype(np.float32)

    def deband(self, image: np.ndarray, rel: np.ndarray) -> np.ndarray:
        """``image`` with band b's rows divided by ``rel[b]`` (a new uint8 image); a
        saturated value (255) stays 255, as :func:`~pipeline.vision.illumination.undo_gain`
        keeps it: its true value is unknown."""
        out = np.empty_like(image)
        # The ratio between band centres interpolated, applied :data:`_DEBAND_ROWS` rows at a
        # time: a whole band at one ratio would leave steps of a few % at its edges.
        h = image.shape[0]
        starts = np.arange(0, h, _DEBAND_ROWS)
        fine = np.interp(starts + 0.5 * _DEBAND_ROWS, self._centres, rel).astype(np.float32)
        levels = np.arange(256, dtype=np.float32)
        luts = np.clip(np.rint(levels[None, :] / fine[:, None]), 0, 255).astype(np.uint8)
        luts[:, 255] = 255
        for k, r0 in enumerate(starts):
            rows = slice(int(r0), int(min(h, r0 + _DEBAND_ROWS)))
            cv2.LUT(image[rows], luts[k], dst=out[rows])
        return out

    def prepare(self, image: np.ndarray) -> np.ndarray:
        """``image`` debanded where it has flicker bands, else ``image`` itself."""
        if not self.enabled:
            return image
        rel = self.measure(image)
        return image if rel is None else self.deband(image, rel)


def _draw(ok: np.ndarray, k: int, seed: int, run: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``k`` flat indices of ``ok`` pixels on the middle row of each band of
    :data:`BAND_ROWS` rows, in ``k // run`` runs of ``run`` neighbours (drawn with ``seed``,
    with replacement where a band has fewer), and which bands have enough."""
    h, w = ok.shape
    n_bands = math.ceil(h / BAND_ROWS)
    rng = np.random.default_rng(seed)
    pix = np.zeros((n_bands, k), np.int64)
    valid = np.zeros(n_bands, bool)
    runs = max(1, k // run)
    step = np.arange(k) % run  # each run's neighbours
    for b in range(n_bands):
        # One row a band, its middle (the rows GainCompensated samples its gain on), and
        # runs of neighbours: a fresh frame is read in a few cache lines a band, not 24.
        y = min(h - 1, b * BAND_ROWS + BAND_ROWS // 2)
        row = ok[y].astype(np.int32)
        if run > 1:  # where all of [i, i + run) are usable
            full = np.convolve(row, np.ones(run, np.int32), "valid") == run
            starts = np.flatnonzero(full)
        else:
            starts = np.flatnonzero(row)
        if starts.size * run >= _MIN_CANDIDATES:
            chosen = np.sort(rng.choice(starts, runs, replace=starts.size < runs))
            pix[b] = y * w + np.repeat(chosen, run)[:k] + step
            valid[b] = True
    if valid.any():
        pix[~valid] = pix[valid][0]  # read but never used: its band's ratio is interpolated
    return pix, valid
