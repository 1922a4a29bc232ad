"""Camera backends of the rig: where the frames come from (simulated, recorded or real).

``open_camera(spec)`` is the one way in; ``spec`` is what ``--camera`` takes:

- ``sim``: the simulator's overhead camera (:mod:`rig.cameras.sim`); needs ``game`` and
  ``actuator`` (a SimActuator on that game), optionally ``renderer`` and ``rate_hz``
- ``file:PATH``: a video file, a folder of images, or an MCAP recording (:mod:`.file`)
- ``opencv:INDEX``: a camera OpenCV opens (:mod:`.opencv`)
- ``spinnaker`` or ``spinnaker:SERIAL``: a FLIR camera through PySpin (:mod:`.spinnaker`)

Each backend imports its heavy or optional dependencies only when opened.
"""

from __future__ import annotations

from rig.cameras.base import Camera, CameraError

SPEC_FORMS = ("sim", "file:PATH", "opencv:INDEX", "spinnaker[:SERIAL]")


class DelegatingCamera(Camera):
    """The :class:`Camera` interface around a backend that has ``grab`` and ``close``
    (the simulated camera); its other attributes read through."""

    def __init__(self, inner):
        self.inner = inner
        self.rate_hz = getattr(inner, "rate_hz", None)

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def grab(self):
        return self.inner.grab()

    def close(self) -> None:
        self.inner.close()


def open_camera(
    spec: str, *, rate_hz: float | None = None, pace: bool = False, **options
) -> Camera:
    """The camera named by ``spec`` (see the module docstring).

    ``rate_hz`` is the frame rate to ask for (a file: the rate to stamp frames with);
    ``pace`` makes a file camera keep real time. ``options`` go to the backend (``game``,
    ``actuator``, ``renderer``, ``view`` for sim; ``width``, ``height`` for opencv;
    ``exposure_us``, ``timeout_ms`` for spinnaker).
    """
    kind, _, arg = spec.partition(":")
    if kind == "sim" and not arg:
        try:
            from rig.cameras.sim import SimCamera
        except ImportError as e:
            raise CameraError(f"the sim camera is not available: {e}") from e
        missing = [k for k in ("game", "actuator") if options.get(k) is None]
        if missing:
            raise CameraError(
                f"camera 'sim' needs {' and '.join(missing)}: the simulated camera films a "
                "PinballGame that a SimActuator drives"
            )
        kw = {k: options[k] for k in ("renderer", "view", "first_counter") if k in options}
        if rate_hz is not None:
            kw["rate_hz"] = rate_hz
        return DelegatingCamera(SimCamera(options["game"], options["actuator"], **kw))
    if kind == "file" and arg:
        from rig.cameras.file import FileCamera

        return FileCamera(arg, rate_hz=rate_hz, pace=pace)
    if kind == "opencv" and arg:
        try:
            index = int(arg)
        except ValueError:
            raise CameraError(f"camera {spec!r}: INDEX must be an integer, e.g. opencv:0") from None
        from rig.cameras.opencv import OpenCVCamera

        kw = {k: options[k] for k in ("width", "height") if k in options}
        return OpenCVCamera(index, rate_hz=rate_hz, **kw)
    if kind == "spinnaker":
        from rig.cameras.spinnaker import SpinnakerCamera

        kw = {k: options[k] for k in ("exposure_us", "timeout_ms") if k in options}
        return SpinnakerCamera(serial=arg or None, rate_hz=rate_hz or 118.0, **kw)
    raise CameraError(f"unknown camera {spec!r}; use one of: {', '.join(SPEC_FORMS)}")


__all__ = ["SPEC_FORMS", "Camera", "CameraError", "DelegatingCamera", "open_camera"]
