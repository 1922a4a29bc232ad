"""dvc stage ``calibrate``: the camera model from ChArUco views (synthetic by default).

With ``calibrate.source: synthetic`` the views are rendered from a known wide-angle camera
(``calibrate.synthetic_camera``) at random poses, so the stage also reports how far the
recovered intrinsics are from the truth; with a folder path it calibrates from the photos
in it, exactly as ``rig calibrate`` does. Writes ``datasets/calibration/camera.yaml``
(OpenCV's names), ``reports/details/calibrate.json`` (views, per-view errors, intrinsics) and
``reports/metrics/calibrate.json`` (the RMS, git-tracked).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from pipeline.camera.calibrate import CalibrationError, calibrate, load_images
from pipeline.camera.charuco import BoardSpec
from pipeline.camera.model import CameraModel
from pipeline.camera.views import board_views
from pipeline.io import write_json
from pipeline.params import load_section
from stages._outputs import details_path, metrics_path, write_metrics

CAMERA_PATH = Path("datasets/calibration/camera.yaml")
DETAILS_PATH = details_path("calibrate")
METRICS_PATH = metrics_path("calibrate")


class SyntheticCamera(BaseModel):
    model_config = ConfigDict(extra="forbid")
    width: int = Field(2048, gt=0)
    height: int = Field(1140, gt=0)
    fx: float = Field(1150.0, gt=0)
    fy: float = Field(1150.0, gt=0)
    cx: float = 1024.0
    cy: float = 570.0
    distortion: list[float] = Field(default=[-0.30, 0.10, 0.0, 0.0, -0.015], min_length=5,
                                    max_length=5)  # fmt: skip


class CalibrateParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    source: str = "synthetic"  # or a folder of photos
    seed: int = 11
    views: int = Field(10, ge=3)
    board: BoardSpec = BoardSpec()  # the printed board; BoardSpec validates it
    synthetic_camera: SyntheticCamera = SyntheticCamera()


def load_params(path: Path) -> CalibrateParams:
    """The ``calibrate`` section of ``path``, validated."""
    return load_section(path, "calibrate", CalibrateParams)


def run(p: CalibrateParams, root: Path) -> dict:
    """Calibrate and write the outputs under ``root``; returns the metrics."""
    spec = p.board
    truth = None
    if p.source == "synthetic":
        c = p.synthetic_camera
        truth = CameraModel(c.width, c.height, [[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1]],
                            c.distortion)  # fmt: skip
        views = board_views(spec, truth, p.views, p.seed)
    else:
        views = load_images(p.source)
    model, errors, report = calibrate(views, spec)
    model.save(root / CAMERA_PATH)
    metrics = {
        "source": p.source,
        "views": len(report.names),
        "views_used": sum(report.used),
        "corners_per_view": dict(zip(report.names, report.corners, strict=True)),
        "rms_px": model.rms,
        "first_pass_rms_px": report.first_pass_rms,
        "per_view_error_px": errors,
        "fx": float(model.camera_matrix[0, 0]),
        "fy": float(model.camera_matrix[1, 1]),
        "cx": float(model.camera_matrix[0, 2]),
        "cy": float(model.camera_matrix[1, 2]),
    }
    if truth is not None:
        k, kt = model.camera_matrix, truth.camera_matrix
        metrics["intrinsics_error"] = {
            name: float(k[i, j] / kt[i, j] - 1)
            for (i, j), name in zip(
                [(0, 0), (1, 1), (0, 2), (1, 2)], ["fx", "fy", "cx", "cy"], strict=True
            )  # fmt: skip
        }
    write_json(root / DETAILS_PATH, metrics)
    write_metrics(root / METRICS_PATH, headline(metrics))
    return metrics


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: the RMS reprojection error."""
    return {"calibration_rms_px": details["rms_px"]}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.calibrate [--params FILE] [--root DIR]``."""
    from stages._cli import stage_main

    return stage_main(
        "calibrate",
        __doc__,
        argv,
        lambda a: run(load_params(a.params), a.root),
        _print,
        user_errors=(CalibrationError,),
    )


def _print(metrics: dict) -> None:
    err = metrics.get("intrinsics_error", {})
    print(f"calibrate: {metrics['views_used']}/{metrics['views']} views, RMS "
          f"{metrics['rms_px']:.3f} px" + (f", intrinsics within {max(map(abs, err.values())):.2%}"
                                           if err else ""))  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
