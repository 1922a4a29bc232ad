"""`rig map`: the playfield mapping found from the fiducials in a captured frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.camera.calibrate import calibrate, load_images
from pipeline.camera.charuco import BoardSpec
from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import overhead_camera
from pipeline.playfield import load_playfield
from rig.cli import main

# OpenCV's tutorial photos, vendored (their README.md gives source and licence)
PHOTOS = Path(__file__).parent / "data" / "charuco-opencv-tutorial"
BOARD = BoardSpec(5, 7, 0.04, 0.02, "DICT_6X6_250", legacy=False)  # the photos' board


def test_map_of_the_simulated_camera_matches_its_pose(tmp_path, capsys):
    out = tmp_path / "mapping.yaml"
    assert main(["map", "--render", "1024x570", "--out", str(out)]) == 0
    assert "in/px between the flippers" in capsys.readouterr().out
    found = PlayfieldMapping.load(out)
    exact = PlayfieldMapping.from_pose(overhead_camera(load_playfield("default"), 1024, 570))
    grid = np.stack(np.meshgrid(np.linspace(0.0, 0.15, 4), np.linspace(0.05, 0.6, 6)), -1)
    xy = grid.reshape(-1, 2)
    err = np.linalg.norm(found.to_playfield(exact.to_pixels(xy)) - xy, axis=1)
    assert err.max() < 1e-3  # under a millimetre over the lower playfield


def test_a_frame_without_the_markers_is_refused_with_what_is_missing(tmp_path, capsys):
    images = load_images(PHOTOS)
    model, _, _ = calibrate(images, BOARD)
    model.save(tmp_path / "camera.yaml")
    argv = ["map", "--camera", f"file:{PHOTOS}", "--camera-model", str(tmp_path / "camera.yaml")]
    assert main([*argv, "--out", str(tmp_path / "m.yaml")]) == 1
    err = capsys.readouterr().err
    assert "found 0 of 6" in err and "missing ids" in err
    assert not (tmp_path / "m.yaml").exists()
