"""One camera frame as every camera backend delivers it: pixels, timestamp, counter, truth.

Real cameras (Spinnaker, OpenCV, a recording) leave ``truth`` as None; the synthetic overhead
camera fills it with the simulator's exact state, which is what the tracking evaluation and
the truth-plus-noise perception path read.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FrameTruth:
    """The simulator's state at the frame's exposure midpoint."""

    ball_visible: bool  # a ball is in play and inside the image
    ball_xy: tuple[float, float] | None  # playfield frame, m (None: no ball in play)
    ball_uv: tuple[float, float] | None  # distorted pixel centre (None: not in the image)
    ball_velocity: tuple[float, float] | None  # playfield frame, m/s
    flippers_up: dict[str, bool] = field(default_factory=dict)  # "left"/"right" -> raised
    flipper_angles: dict[str, float] = field(default_factory=dict)  # rad, playfield frame


@dataclass(frozen=True)
class Frame:
    """A colour image (H, W, 3) uint8 in BGR order, OpenCV's, with its capture metadata."""

    image: np.ndarray
    t_ns: int  # int64 ns on the camera clock (exposure start)
    counter: int  # frame counter; a gap means dropped frames
    truth: FrameTruth | None = None
