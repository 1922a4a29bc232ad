"""The camera interface every rig backend implements: ``grab()`` one frame, ``frames()`` them all.

A backend hands out :class:`~pipeline.camera.frame.Frame` objects (BGR uint8, int64 ns
timestamp, frame counter) and a new image array per frame, so that the data buffer may hold
on to a frame while the camera goes on.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator

from pipeline.camera.frame import Frame


class CameraError(RuntimeError):
    """A camera could not be opened or stopped delivering; the message says which and why."""


class Camera(ABC):
    """A source of frames. ``rate_hz`` is the nominal frame rate (None where unknown)."""

    rate_hz: float | None = None

    @abstractmethod
    def grab(self) -> Frame | None:
        """The next frame, or None at the end of the stream (a file's end, or after close)."""

    def frames(self) -> Iterator[Frame]:
        """Every frame until the stream ends."""
        while (frame := self.grab()) is not None:
            yield frame

    def close(self) -> None:  # noqa: B027 - backends holding nothing need nothing here
        """Free the device or file; safe to call twice."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
