"""``rig calibrate``: a camera model from a folder of photos of a printed ChArUco board."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from pipeline.camera.calibrate import CalibrationError, calibrate, load_images
from pipeline.camera.charuco import BoardSpec
from rig.stop import note_saved

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"}


def parse_squares(text: str) -> tuple[int, int]:
    """'5x7' -> (5, 7)."""
    try:
        x, y = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--squares must look like 5x7, got {text!r}") from None
    return x, y


def capture_views(camera, spec: BoardSpec, folder: Path, views: int, every: int, min_corners: int):
    """Write ``views`` frames of ``camera`` that show the board (>= ``min_corners`` corners),
    at least ``every`` frames apart, into ``folder`` as PNGs; returns how many were written.

    Spacing the views keeps near-duplicates of one pose out: calibration needs varied poses.
    """
    from pipeline.camera.charuco import detect

    check_capture_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    board = spec.build()
    written, last = 0, None
    try:
        for k, frame in enumerate(camera.frames()):
            if written >= views:
                break
            if last is not None and k - last < every:
                continue
            if frame.image.size == 0:
                raise ValueError(
                    "this camera delivers no pixels: capture the board with a real one"
                )
            corners, _ = detect(frame.image, board)
            if len(corners) < min_corners:
                continue
            cv2.imwrite(str(folder / f"view_{written:03d}.png"), frame.image)
            written, last = written + 1, k
            print(f"  captured frame {frame.counter}: {len(corners)} corners")
    except KeyboardInterrupt as stop:
        note_saved(stop, f"{written} views captured into {folder}")
        raise
    return written


def check_capture_folder(folder: Path) -> None:
    """Refuse to capture into a file or a folder that already holds images: new views are
    never mixed with old ones."""
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--images {folder}: is a file; capture into a new folder")
    if folder.is_dir() and any(p.suffix.lower() in IMAGE_SUFFIXES for p in folder.iterdir()):
        raise ValueError(f"--images {folder} already holds images: capture into a new folder")


class _Views:
    """Board views of the synthetic overhead camera as a camera's frames."""

    def __init__(self, images):
        self._images = list(images)

    def frames(self):
        from pipeline.camera.frame import Frame

        for k, image in enumerate(self._images):
            bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
            yield Frame(bgr, k, k)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def _board_camera(args: argparse.Namespace, spec: BoardSpec):
    """The camera to capture the board from: ``--camera``; for ``sim`` the synthetic
    overhead camera of ``--params`` (at the ``--render`` size) looking at the board at
    random poses."""
    if args.camera != "sim":
        from rig.cameras import open_camera

        return open_camera(args.camera, rate_hz=args.fps)
    from rig.commands.common import loop_profile, make_renderer

    if args.render is None:
        args.render = (2048, 1140)
    camera = make_renderer(args, loop_profile(args))
    views = camera.charuco_views(spec, args.views * args.every, args.seed)
    return _Views(image for _, image in views)


def run(args: argparse.Namespace) -> int:
    """Calibrate, print what each view gave, write the model; 1 on a user error."""
    try:
        squares_x, squares_y = parse_squares(args.squares)
        spec = BoardSpec(
            squares_x=squares_x,
            squares_y=squares_y,
            square_length=args.square,
            marker_length=args.marker,
            dictionary=args.dictionary,
            legacy=args.legacy,
        )
        if args.capture:
            from rig.cameras import CameraError

            check_capture_folder(Path(args.images))  # before the camera: views take a while
            try:
                with _board_camera(args, spec) as camera:
                    n = capture_views(
                        camera, spec, Path(args.images), args.views, args.every, args.min_corners
                    )
            except CameraError as e:
                raise ValueError(str(e)) from e
            print(f"captured {n} views into {args.images}")
            if n < 3:
                raise CalibrationError(f"only {n} views showed the board; calibration needs >= 3")
        views = load_images(args.images)
        model, errors, report = calibrate(views, spec, second_pass=not args.no_second_pass)
    except (ValueError, CalibrationError) as exc:
        print(f"rig calibrate: {exc}", file=sys.stderr)
        return 1

    print(f"board {squares_x}x{squares_y}, {spec.corner_count} corners when fully visible")
    for name, first, count, used in zip(
        report.names, report.first_pass_corners, report.corners, report.used, strict=True
    ):
        error = f"{errors[name]:.3f} px" if used else "not used"
        passes = f"{first} -> {count}" if report.second_pass else f"{count}"
        print(f"  {name}: {passes} corners, reprojection {error}")
    if report.second_pass:
        print(f"first pass RMS {report.first_pass_rms:.4f} px")
    print(f"RMS {model.rms:.4f} px over {sum(report.used)} views")
    k = model.camera_matrix
    print(f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f}")
    print("distortion k1 k2 p1 p2 k3:", " ".join(f"{d:.5g}" for d in model.distortion_coefficients))
    model.save(args.out)
    print(f"wrote {args.out}")
    return 0
