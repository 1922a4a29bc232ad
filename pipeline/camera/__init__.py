"""Camera model and ChArUco calibration of the overhead camera (thesis section 4.1)."""

from pipeline.camera.model import CameraModel, CameraModelError

__all__ = ["CameraModel", "CameraModelError"]
