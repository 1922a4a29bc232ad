"""``spinnaker``: a FLIR / Teledyne machine-vision camera through PySpin (thesis 4.1: a
Blackfly S BFS-U3-32S4C at 118 fps).

PySpin is imported only when this camera is opened: it is not on PyPI and most machines
running the rig against the simulator never have it. Frames carry the camera's own frame ID
and timestamp (its clock, ns), so a gap in the counter is a frame the camera dropped. The
camera's Line1 is set to output ExposureActive: that is the sync pulse the actuator's
microcontroller latches on ICP1 (thesis Figure 5.6).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.camera.frame import Frame
from rig.cameras.base import Camera, CameraError

INSTALL_HELP = (
    "the spinnaker camera needs PySpin, which is not installed. PySpin is not on PyPI: "
    "1) download and install the Spinnaker SDK for your OS from Teledyne FLIR (Spinnaker SDK "
    "download page; on Linux also run its configure script so your user may use USB3 "
    "cameras), 2) from the same page download the matching Python wheel "
    "(spinnaker_python-<version>-cp<python>-...whl) for this Python, 3) install it into the "
    "project's environment: `.venv/bin/pip install spinnaker_python-*.whl`. "
    "Without a FLIR camera use --camera sim, file:PATH or opencv:INDEX."
)

# FLIR pixel format name -> OpenCV conversion to BGR (None: already BGR). OpenCV's short
# Bayer names are offset by one pixel from the sensor's, its four-letter aliases are not.
_TO_BGR = {
    "BGR8": None,
    "RGB8": cv2.COLOR_RGB2BGR,
    "Mono8": cv2.COLOR_GRAY2BGR,
    "BayerRG8": cv2.COLOR_BayerRGGB2BGR,
    "BayerBG8": cv2.COLOR_BayerBGGR2BGR,
    "BayerGB8": cv2.COLOR_BayerGBRG2BGR,
    "BayerGR8": cv2.COLOR_BayerGRBG2BGR,
}


def to_bgr(array: np.ndarray, pixel_format: str) -> np.ndarray:
    """A camera buffer of ``pixel_format`` as a new BGR uint8 image (H, W, 3)."""
    if pixel_format not in _TO_BGR:
        raise CameraError(
            f"spinnaker camera: pixel format {pixel_format!r} is not supported; set the camera "
            f"to one of {', '.join(_TO_BGR)}"
        )
    code = _TO_BGR[pixel_format]
    array = np.ascontiguousarray(array, dtype=np.uint8)
    return array.copy() if code is None else cv2.cvtColor(array, code)


def import_pyspin():
    """The PySpin module, or a CameraError that says how to install it."""
    try:
        import PySpin
    except ImportError as e:
        raise CameraError(INSTALL_HELP) from e
    return PySpin


class SpinnakerCamera(Camera):
    """The first FLIR camera (or the one with ``serial``), free-running at ``rate_hz``.

    ``exposure_us`` fixes the exposure (auto exposure off: its changes would move the
    background model's colours); ``timeout_ms`` bounds the wait for one frame.
    """

    def __init__(
        self,
        serial: str | None = None,
        rate_hz: float | None = 118.0,
        exposure_us: float | None = None,
        timeout_ms: int = 1000,
        sync_line: str | None = "Line1",
    ):
        ps = self._ps = import_pyspin()
        self.timeout_ms = int(timeout_ms)
        self.incomplete = 0  # frames the camera delivered incomplete (dropped here, counted)
        self._system = ps.System.GetInstance()
        self._cams = self._system.GetCameras()
        self._cam = None
        try:
            if self._cams.GetSize() == 0:
                raise CameraError("spinnaker camera: PySpin finds no camera; check the USB3 cable")
            cam = self._cams.GetBySerial(serial) if serial else self._cams.GetByIndex(0)
            if cam is None or not cam.IsValid():
                raise CameraError(f"spinnaker camera: no camera with serial {serial}")
            cam.Init()
            self._cam = cam
            cam.AcquisitionMode.SetValue(ps.AcquisitionMode_Continuous)
            if exposure_us is not None:
                cam.ExposureAuto.SetValue(ps.ExposureAuto_Off)
                cam.ExposureTime.SetValue(float(exposure_us))
            if rate_hz is not None:
                cam.AcquisitionFrameRateEnable.SetValue(True)
                cam.AcquisitionFrameRate.SetValue(float(rate_hz))
            if sync_line is not None:
                cam.LineSelector.SetValue(getattr(ps, f"LineSelector_{sync_line}"))
                cam.LineMode.SetValue(ps.LineMode_Output)
                cam.LineSource.SetValue(ps.LineSource_ExposureActive)
            self.rate_hz = float(cam.AcquisitionFrameRate.GetValue())
            cam.BeginAcquisition()
        except ps.SpinnakerException as e:
            self.close()
            raise CameraError(f"spinnaker camera: {e}") from e
        except BaseException:
            self.close()
            raise

    def grab(self) -> Frame | None:
        if self._cam is None:
            return None
        ps = self._ps
        while True:
            try:
                image = self._cam.GetNextImage(self.timeout_ms)
            except ps.SpinnakerException as e:
                raise CameraError(
                    f"spinnaker camera: no frame within {self.timeout_ms} ms: {e}"
                ) from e
            try:
                if image.IsIncomplete():
                    self.incomplete += 1
                    continue
                # The buffer goes back to the driver on Release: convert (copy) first.
                bgr = to_bgr(image.GetNDArray(), image.GetPixelFormatName())
                return Frame(bgr, int(image.GetTimeStamp()), int(image.GetFrameID()))
            finally:
                image.Release()

    def close(self) -> None:
        cam, self._cam = self._cam, None
        if cam is not None:
            try:
                if cam.IsStreaming():
                    cam.EndAcquisition()
                cam.DeInit()
            finally:
                del cam
        if getattr(self, "_cams", None) is not None:
            self._cams.Clear()
            self._cams = None
        if getattr(self, "_system", None) is not None:
            self._system.ReleaseInstance()
            self._system = None
