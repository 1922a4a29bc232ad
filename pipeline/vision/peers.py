"""OpenCV's MOG2 (Zivkovic's adaptive GMM) as a peer background model for the tracker.

MOG2 keeps its own full-frame model and answers for whole frames only, so the wrapper runs
``apply`` once per frame (``begin_frame``, which the tracker calls first) and then hands
crops of that one mask to the tracker's steps like our models do. Primed on the same N
empty-table frames as our GMM; during play its learning rate is ``learning_rate`` (0: frozen,
as the thesis froze its own model, so a ball at rest is not learnt into the background;
-1: OpenCV's automatic rate 1/history). MOG2 labels shadows 127: step 2 (threshold above
127) drops them.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.vision.background import _check_frame
from pipeline.vision.steps import Region, clip_region, crop, sample


class MOG2Background:
    """``cv2.createBackgroundSubtractorMOG2`` behind the tracker's ``foreground`` interface.

    ``var_threshold`` is a squared Mahalanobis distance: 6.25 is the thesis' 2.5 sigma.
    """

    kind = "mog2"

    def __init__(
        self,
        shape: tuple[int, int, int],
        history: int = 100,
        var_threshold: float = 6.25,
        detect_shadows: bool = True,
        learning_rate: float = 0.0,
    ):
        self.shape = tuple(int(v) for v in shape)
        self.learning_rate = float(learning_rate)
        self.mog2 = cv2.createBackgroundSubtractorMOG2(
            history=int(history), varThreshold=float(var_threshold), detectShadows=detect_shadows
        )
        self._mask: np.ndarray | None = None
        self._image_id: int | None = None

    def prime(self, frames) -> MOG2Background:
        """Learn the background from empty-table frames (each at OpenCV's rate 1/n)."""
        for i, f in enumerate(frames):
            # A decreasing rate 1/(i+1) makes the model the running average of all frames,
            # as our models are fitted to all N at once.
            self.mog2.apply(_check_frame(f, self.shape), learningRate=1.0 / (i + 1))
        return self

    def begin_frame(self, image: np.ndarray) -> None:
        """Run MOG2 on the whole ``image`` once; ``foreground`` then crops its mask."""
        self._mask = self.mog2.apply(image, learningRate=self.learning_rate)
        self._image_id = id(image)

    def foreground(self, image: np.ndarray, region: Region | None = None) -> np.ndarray:
        """MOG2's mask (0, 127 shadow, 255) of ``image`` inside ``region``."""
        if self._mask is None or self._image_id != id(image):
            self.begin_frame(_check_frame(image, self.shape))
        return crop(self._mask, clip_region(region, self._mask.shape))

    def coarse(self, stride: int) -> _CoarseMOG2:
        """The same mask read at every ``stride``-th pixel (the tracker's coarse pass)."""
        return _CoarseMOG2(self, stride)


class _CoarseMOG2:
    def __init__(self, parent: MOG2Background, stride: int):
        self.parent, self.stride = parent, stride

    def foreground(self, image: np.ndarray, region: Region | None = None) -> np.ndarray:
        mask = self.parent._mask
        if mask is None:
            raise RuntimeError("MOG2Background.begin_frame must run before the coarse pass")
        return sample(mask, None, self.stride)

    def region_foreground(self, image: np.ndarray, region: Region) -> np.ndarray:
        """MOG2's mask of ``image`` at every ``stride``-th pixel of ``region``."""
        return sample(self.parent.foreground(image), region, self.stride)
