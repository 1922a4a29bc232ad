"""``opencv:INDEX``: a camera that OpenCV's VideoCapture opens (a webcam, a V4L2 device).

Such a camera has no frame counter or hardware clock of its own that OpenCV exposes
portably, so each frame is stamped with the host's monotonic clock when it arrives, and
counted by the backend. A gap in that count cannot show a dropped frame; use a machine-vision
camera (Spinnaker) where frame drops matter.
"""

from __future__ import annotations

import time

import cv2

from pipeline.camera.frame import Frame
from rig.cameras.base import Camera, CameraError


class OpenCVCamera(Camera):
    """Device ``index`` at an optional ``width`` x ``height`` and ``rate_hz``."""

    def __init__(
        self,
        index: int,
        width: int | None = None,
        height: int | None = None,
        rate_hz: float | None = None,
    ):
        self.index = int(index)
        cap = cv2.VideoCapture(self.index)
        if not cap.isOpened():
            cap.release()
            raise CameraError(
                f"opencv camera: no camera at index {self.index} (OpenCV cannot open it); "
                "check the device is plugged in and not in use, or try another index"
            )
        for prop, value in (
            (cv2.CAP_PROP_FRAME_WIDTH, width),
            (cv2.CAP_PROP_FRAME_HEIGHT, height),
            (cv2.CAP_PROP_FPS, rate_hz),
        ):
            if value is not None:
                cap.set(prop, float(value))
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.rate_hz = float(fps) if fps and fps > 0 else rate_hz
        self._capture: cv2.VideoCapture | None = cap
        self._k = 0

    def grab(self) -> Frame | None:
        if self._capture is None:
            return None
        ok, image = self._capture.read()
        t_ns = time.monotonic_ns()
        if not ok:
            raise CameraError(f"opencv camera {self.index}: the device stopped delivering frames")
        frame = Frame(image, t_ns, self._k)
        self._k += 1
        return frame

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
