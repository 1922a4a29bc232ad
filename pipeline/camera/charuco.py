"""ChArUco board definition and detection with the OpenCV 5 API (see ../shared/NOTES.md)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.camera.model import CameraModel


@dataclass(frozen=True)
class BoardSpec:
    """A printed ChArUco board: squares across (x) and down (y), lengths in metres."""

    squares_x: int = 5
    squares_y: int = 7
    square_length: float = 0.04
    marker_length: float = 0.02
    dictionary: str = "DICT_6X6_250"
    # Prints made before OpenCV 4.6 (or by calib.io) with an even row count use the old layout;
    # reading them without this flag finds every marker and no corners.
    legacy: bool = False

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise ValueError(f"a board needs >= 2x2 squares, got {self.squares_x}x{self.squares_y}")
        if not 0 < self.marker_length < self.square_length:
            raise ValueError(
                f"need 0 < marker length ({self.marker_length}) < square length "
                f"({self.square_length})"
            )
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_6X6_250)")

    @property
    def corner_count(self) -> int:
        """ChArUco corners of a fully visible board (the inner chessboard corners)."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    def build(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_length, self.marker_length, dictionary
        )
        board.setLegacyPattern(self.legacy)
        return board


def detect(
    gray: np.ndarray, board: cv2.aruco.CharucoBoard, camera: CameraModel | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners (N, 2) float32 and their ids (N,) int32; empty arrays when none.

    With ``camera`` the detector interpolates corners through the distortion model, which
    finds corners a plain homography misses under a strong wide-angle lens.
    """
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
    params = cv2.aruco.CharucoParameters()
    if camera is not None:
        params.cameraMatrix = camera.camera_matrix
        params.distCoeffs = camera.distortion_coefficients.reshape(1, -1)
    detector = cv2.aruco.CharucoDetector(board, params)
    corners, ids, _, _ = detector.detectBoard(gray)
    if corners is None or ids is None or len(ids) == 0:
        return np.empty((0, 2), np.float32), np.empty((0,), np.int32)
    # 5.x returns (N, 2) and (N,), 4.x (N, 1, 2) and (N, 1): accept either.
    return corners.reshape(-1, 2).astype(np.float32), ids.reshape(-1).astype(np.int32)


def board_image(spec: BoardSpec, px_per_square: int = 100, margin_px: int | None = None):
    """A printable uint8 image of the board, ``px_per_square`` pixels per square.

    Returns (image, margin): the board's (0, 0) object point lies at pixel (margin, margin)
    and one metre spans ``px_per_square / square_length`` pixels.
    """
    margin = px_per_square // 2 if margin_px is None else margin_px
    size = (
        spec.squares_x * px_per_square + 2 * margin,
        spec.squares_y * px_per_square + 2 * margin,
    )
    return spec.build().generateImage(size, marginSize=margin), margin
