"""``file:PATH``: frames from a video file, a folder of images or an MCAP recording.

A recording keeps its own timestamps, counters and (for simulated sessions) truth. A video or
an image folder has none worth trusting, so frame k is stamped k / fps: a video's fps comes
from its container unless ``rate_hz`` is given, a folder's must be given or is the thesis
camera's 118 fps. ``pace=True`` hands frames out at that rate against the wall clock, like a
live camera; by default they come as fast as they are taken (a dry run or a replay).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera.frame import Frame
from rig.cameras.base import Camera, CameraError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mkv", ".mov", ".m4v", ".webm", ".mjpeg", ".mjpg")
DEFAULT_RATE_HZ = 118.0  # the thesis' Blackfly S at full resolution
NS_PER_S = 1_000_000_000


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


class FileCamera(Camera):
    """Frames of ``path`` (see the module docstring); ``rate_hz`` overrides a video's fps."""

    def __init__(self, path: str | Path, rate_hz: float | None = None, pace: bool = False):
        self.path = Path(path)
        if rate_hz is not None and not rate_hz > 0:
            raise CameraError(f"file camera: rate_hz must be > 0, got {rate_hz}")
        self.pace = pace
        self._capture: cv2.VideoCapture | None = None
        self._k = 0
        self._start_ns: int | None = None
        self._closed = False
        if not self.path.exists():
            raise CameraError(f"file camera: {self.path} does not exist")
        if self.path.is_dir() and not (self.path / "recording.mcap").exists():
            self.kind = "images"
            self._files = sorted(
                p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not self._files:
                raise CameraError(
                    f"file camera: {self.path} holds no images ({', '.join(IMAGE_SUFFIXES)})"
                    " and no recording.mcap"
                )
            self.rate_hz = float(rate_hz or DEFAULT_RATE_HZ)
        elif self.path.is_dir() or self.path.suffix.lower() == ".mcap":
            from rig.recorder import read_recording  # the recorder pulls in mcap and pyarrow

            self.kind = "recording"
            self.recording = read_recording(self.path)
            self._stream: Iterator[Frame] = self.recording.frames()
            fps = self.recording_rate()
            self.rate_hz = float(rate_hz or fps) if (rate_hz or fps) else None
        elif self.path.suffix.lower() in VIDEO_SUFFIXES:
            self.kind = "video"
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise CameraError(f"file camera: OpenCV cannot open the video {self.path}")
            self._capture = cap
            fps = cap.get(cv2.CAP_PROP_FPS)
            if rate_hz is None and not (fps and np.isfinite(fps) and fps > 0):
                raise CameraError(
                    f"file camera: {self.path} states no frame rate; give one (--fps)"
                )
            self.rate_hz = float(rate_hz or fps)
        else:
            raise CameraError(
                f"file camera: {self.path} is neither an image folder, a recording (.mcap or "
                f"its folder) nor a video ({', '.join(VIDEO_SUFFIXES)})"
            )

    def recording_rate(self) -> float | None:
        """A recording's frame rate as its metadata states it (None if it does not)."""
        # The metadata record comes first in the file; reading one message fills info.
        first = self.recording.messages({"/ball"})
        next(first, None)
        first.close()
        rate = self.recording.info.get("rate_hz")
        return float(rate) if rate else None

    def _stamp(self) -> int:
        return round(self._k * NS_PER_S / self.rate_hz)

    def _wait(self, t_ns: int) -> None:
        """Hold frame k until its due time: k / rate_hz after the first (a recording of
        several simulated shots restarts its clock per shot, so its stamps cannot pace it;
        one without a stated rate is paced by its stamps, never backwards)."""
        now = time.monotonic_ns()
        if self._start_ns is None:
            self._start_ns, self._first_ns, self._due = now, t_ns, now
        if self.rate_hz:
            due = self._start_ns + round(self._k * NS_PER_S / self.rate_hz)
        else:
            due = max(self._due, self._start_ns + t_ns - self._first_ns)
        self._due = due
        while (left := due - time.monotonic_ns()) > 0:
            time.sleep(min(left / NS_PER_S, 0.05))

    def grab(self) -> Frame | None:
        if self._closed:
            return None
        if self.kind == "images":
            if self._k >= len(self._files):
                return None
            path = self._files[self._k]
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise CameraError(f"file camera: {path} cannot be read as an image")
            if image.dtype != np.uint8:
                raise CameraError(f"file camera: {path} is {image.dtype}, not 8-bit")
            frame = Frame(_as_bgr(image), self._stamp(), self._k)
        elif self.kind == "video":
            ok, image = self._capture.read()
            if not ok:
                return None
            frame = Frame(_as_bgr(image), self._stamp(), self._k)
        else:
            frame = next(self._stream, None)
            if frame is None:
                return None
        if self.pace:
            self._wait(frame.t_ns)
        self._k += 1
        return frame

    def close(self) -> None:
        self._closed = True
        if self._capture is not None:
            self._capture.release()
            self._capture = None
