"""The calibrate stage: synthetic wide-angle views of a known camera, recovered."""

from __future__ import annotations

import json

import yaml

from pipeline.camera import CameraModel
from stages import calibrate, report


def test_synthetic_calibration_recovers_the_camera_and_reports_it(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"calibrate": {"source": "synthetic", "seed": 11,
                                                    "views": 6}}))  # fmt: skip
    assert calibrate.main(["--params", str(params), "--root", str(tmp_path)]) == 0
    model = CameraModel.load(tmp_path / calibrate.CAMERA_PATH)
    assert (model.image_width, model.image_height) == (2048, 1140)
    m = json.loads((tmp_path / calibrate.DETAILS_PATH).read_text())
    assert m["rms_px"] < 0.3
    assert max(abs(v) for v in m["intrinsics_error"].values()) < 0.01
    section = report.calibration_section(tmp_path)
    assert section is not None and "RMS" in "".join(section.items)


def test_bad_params_name_the_key(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"calibrate": {"views": 1}}))
    assert calibrate.main(["--params", str(params), "--root", str(tmp_path)]) == 2
