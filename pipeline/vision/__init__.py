"""Image processing for the overhead camera: background models (thesis section 4.2.2)."""

from pipeline.vision.background import (
    AveragingBackground,
    FrameError,
    GMMBackground,
    Mixture,
    fit_mixture,
    load_background,
)

__all__ = [
    "AveragingBackground",
    "FrameError",
    "GMMBackground",
    "Mixture",
    "fit_mixture",
    "load_background",
]
