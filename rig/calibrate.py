"""``rig calibrate``: a camera model from a folder of photos of a printed ChArUco board."""

from __future__ import annotations

import argparse
import sys

from pipeline.camera.calibrate import CalibrationError, calibrate, load_images
from pipeline.camera.charuco import BoardSpec


def parse_squares(text: str) -> tuple[int, int]:
    """'5x7' -> (5, 7)."""
    try:
        x, y = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--squares must look like 5x7, got {text!r}") from None
    return x, y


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
