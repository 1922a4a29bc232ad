"""`rig map` without fiducials: from picked pixel <-> playfield points, from the playfield's
four corners, and with a mask polygon; every bad input refused in one line, nothing written.

The points come from posed synthetic cameras (``overhead_camera``): known playfield points
projected to pixels with 0.3 px of seeded noise, as a person clicking them would give.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.overhead import lower_playfield_box, overhead_camera
from pipeline.camera.points import CORNER_NAMES
from pipeline.playfield import load_playfield
from rig.cli import main

NOISE_PX = 0.3
INCH = 0.0254


@pytest.fixture(scope="module")
def pf():
    return load_playfield("default")


@pytest.fixture(scope="module")
def camera(pf):
    """The project's overhead camera at 1024x570 (its 8.5 mm wide lens), slightly tilted."""
    return overhead_camera(pf, 1024, 570, tilt_deg=(1.5, -1.0), roll_deg=0.7)


@pytest.fixture(scope="module")
def phone(pf):
    """A 854x480 camera seeing the whole table from a slant, no lens distortion."""
    t = pf.table
    centre = ((t.x_min + t.x_max) / 2, (t.y_min + t.y_max) / 2)
    return overhead_camera(
        pf, 854, 480, in_per_px=0.0246, look_at=centre, distortion=(0.0,) * 5,
        tilt_deg=(8.0, 3.0), roll_deg=3.0,
    )  # fmt: skip


def _grid(pf, n: int, inset: float) -> np.ndarray:
    x0, x1, y0, y1 = lower_playfield_box(pf)
    g = np.meshgrid(np.linspace(x0 + inset, x1 - inset, n), np.linspace(y0 + inset, y1 - inset, n))
    return np.stack(g, axis=-1).reshape(-1, 2)


def _picked(cam, xy: np.ndarray, seed: int = 0) -> np.ndarray:
    return cam.project(xy) + np.random.default_rng(seed).normal(0.0, NOISE_PX, xy.shape)


def _write_points(path, px, xy, key="xy", scale=1.0):
    rows = [{"px": p.tolist(), key: (q / scale).tolist()} for p, q in zip(px, xy, strict=True)]
    path.write_text(yaml.safe_dump(rows))
    return str(path)


def _held_out_error(mapping: PlayfieldMapping, cam, xy: np.ndarray) -> np.ndarray:
    """Per point, metres between the truth and where the mapping puts its exact pixel."""
    return np.linalg.norm(mapping.to_playfield(cam.project(xy)) - xy, axis=1)


def test_points_through_the_camera_model_match_the_truth_and_the_fiducials(pf, tmp_path, capsys):
    cam = overhead_camera(pf, 1024, 570)  # the --render camera of params.yaml
    cam.save(tmp_path / "camera.yaml")
    xy = _grid(pf, 4, 0.01)  # 16 points over the lower playfield
    points = _write_points(tmp_path / "points.yaml", _picked(cam, xy), xy)
    out = tmp_path / "mapping.yaml"
    argv = ["map", "--points", points, "--camera-model", str(tmp_path / "camera.yaml")]
    assert main([*argv, "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "16 points, reprojection RMS" in said and "lens distortion is ignored" not in said
    rms_px = float(said.split("RMS ")[1].split(" px")[0])
    assert rms_px < 2 * NOISE_PX  # the residual of 0.3 px noise, not of a wrong fit
    found = PlayfieldMapping.load(out)
    held_out = _grid(pf, 7, 0.03)
    # 0.3 px of click noise at ~0.5 mm/px, averaged over 16 points: well under a millimetre.
    assert _held_out_error(found, cam, held_out).max() < 1e-3
    # The fiducial mapping of the same camera (markers rendered and found) agrees with it.
    fiducial = tmp_path / "fiducial.yaml"
    assert main(["map", "--render", "1024x570", "--out", str(fiducial)]) == 0
    by_markers = PlayfieldMapping.load(fiducial)
    uv = cam.project(held_out)
    apart = np.linalg.norm(found.to_playfield(uv) - by_markers.to_playfield(uv), axis=1)
    assert apart.max() < 1.5e-3


def test_points_without_a_camera_model_are_a_plain_homography(pf, tmp_path, capsys):
    """No lens distortion to ignore: the plain pixel homography is as good as the truth
    allows, and the assumed focal length still corrects most of the ball's parallax."""
    cam = overhead_camera(pf, 1024, 570, tilt_deg=(1.5, -1.0), distortion=(0.0,) * 5)
    xy = _grid(pf, 4, 0.01)
    points = _write_points(tmp_path / "p.yaml", _picked(cam, xy), xy, key="xy_in", scale=INCH)
    out = tmp_path / "m.yaml"
    assert main(["map", "--points", points, "--image-size", "1024x570", "--out", str(out)]) == 0
    assert "no --camera-model: lens distortion is ignored" in capsys.readouterr().out
    found = PlayfieldMapping.load(out)
    held_out = _grid(pf, 7, 0.03)
    assert _held_out_error(found, cam, held_out).max() < 1e-3
    r = pf.ball.radius
    ball_px = cam.project(np.column_stack([held_out, np.full(len(held_out), r)]))
    raw = np.linalg.norm(found.to_playfield(ball_px) - held_out, axis=1)
    corrected = np.linalg.norm(found.at_height(r).to_playfield(ball_px) - held_out, axis=1)
    assert corrected.max() < 0.5 * raw.max()  # measured: 2.4 mm against 7.5 mm


def test_a_distorting_lens_without_its_model_costs_millimetres_not_centimetres(
    camera, pf, tmp_path, capsys
):
    xy = _grid(pf, 4, 0.01)
    rows = ["u,v,x,y"] + [
        f"{p[0]},{p[1]},{q[0]},{q[1]}" for p, q in zip(_picked(camera, xy), xy, strict=True)
    ]
    (tmp_path / "p.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "m.yaml"
    argv = ["map", "--points", str(tmp_path / "p.csv"), "--image-size", "1024x570"]
    assert main([*argv, "--out", str(out)]) == 0
    rms_px = float(capsys.readouterr().out.split("RMS ")[1].split(" px")[0])
    assert 2.0 < rms_px < 10.0  # measured 5.9: the barrel the homography cannot bend
    err = _held_out_error(PlayfieldMapping.load(out), camera, _grid(pf, 7, 0.03))
    assert 1e-3 < err.max() < 0.015  # measured 8.9 mm


def test_corners_and_size_map_the_table_with_the_origin_at_its_bottom_left(
    phone, pf, tmp_path, capsys
):
    t = pf.table
    corners_xy = np.array(
        [(t.x_min, t.y_min), (t.x_max, t.y_min), (t.x_max, t.y_max), (t.x_min, t.y_max)]
    )
    uv = np.round(_picked(phone, corners_xy), 3)  # as typed on the command line
    size = f"{t.x_max - t.x_min}x{t.y_max - t.y_min}"
    out = tmp_path / "m.yaml"
    argv = ["map", "--corners", ",".join(f"{c:g}" for c in uv.ravel()), "--size", size]
    assert main([*argv, "--image-size", "854x480", "--out", str(out)]) == 0
    assert "4 points fit exactly" in capsys.readouterr().out
    found = PlayfieldMapping.load(out)
    g = np.meshgrid(np.linspace(t.x_min, t.x_max, 5), np.linspace(t.y_min, t.y_max, 5))
    table = np.stack(g, axis=-1).reshape(-1, 2)
    origin = np.array([t.x_min, t.y_min])  # the corner form's frame starts at bottom-left
    err = np.linalg.norm(found.to_playfield(phone.project(table)) - (table - origin), axis=1)
    assert err.max() < 2e-3  # 0.3 px on four corners at ~1.4 mm/px
    # The same corners in a points file's `corners:` form (inches) give the same mapping.
    width_in, height_in = (t.x_max - t.x_min) / INCH, (t.y_max - t.y_min) / INCH
    doc = {"corners": uv.tolist(), "size_in": [width_in, height_in]}
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(doc))
    again = tmp_path / "again.yaml"
    argv = ["map", "--points", str(tmp_path / "c.yaml"), "--image-size", "854x480"]
    assert main([*argv, "--out", str(again)]) == 0
    np.testing.assert_allclose(PlayfieldMapping.load(again).homography, found.homography)


def test_the_mask_polygon_travels_in_the_mapping(camera, pf, tmp_path):
    camera.save(tmp_path / "camera.yaml")
    xy = _grid(pf, 3, 0.01)
    points = _write_points(tmp_path / "p.yaml", _picked(camera, xy), xy)
    polygon = [[100, 40], [950, 60], [990, 540], [60, 520]]
    (tmp_path / "mask.json").write_text(json.dumps(polygon))  # JSON is YAML too
    out = tmp_path / "m.yaml"
    argv = ["map", "--points", points, "--camera-model", str(tmp_path / "camera.yaml")]
    assert main([*argv, "--mask-polygon", str(tmp_path / "mask.json"), "--out", str(out)]) == 0
    found = PlayfieldMapping.load(out)
    np.testing.assert_array_equal(found.mask_polygon, np.array(polygon, float))
    # The tracker maps the ball through at_height: the polygon stays with it.
    np.testing.assert_array_equal(found.at_height(0.0135).mask_polygon, found.mask_polygon)
    # A mapping without one reads back without one (the fiducial files of before).
    camera_only = PlayfieldMapping(found.camera, found.homography)
    camera_only.save(tmp_path / "plain.yaml")
    assert PlayfieldMapping.load(tmp_path / "plain.yaml").mask_polygon is None


# -- bad input: one line naming the file or flag and the point, exit 1, nothing written -------

GOOD_XY = [(0.0, 0.1), (0.15, 0.1), (0.15, 0.4), (0.0, 0.4), (0.07, 0.25), (0.1, 0.3)]


def _points_yaml(cam, xy, edit=None) -> str:
    xy = np.array(xy, float)
    rows = [{"px": p.tolist(), "xy": q.tolist()} for p, q in zip(cam.project(xy), xy, strict=True)]
    if edit is not None:
        edit(rows)
    return yaml.safe_dump(rows)


def _set(i, key, value):
    def edit(rows):
        rows[i][key] = value

    return edit


def _bad_cases(cam):
    swapped = [(y, x) for x, y in GOOD_XY]
    w = cam.project(np.array(GOOD_XY))
    far = w.copy()
    far[4] += (0.0, 80.0)  # one point clicked 80 px off
    off = [{"px": p.tolist(), "xy": list(q)} for p, q in zip(far, GOOD_XY, strict=True)]
    line = [(0.0, 0.1 * k) for k in range(5)]
    three = [(0.0, 0.1), (0.05, 0.1), (0.1, 0.1), (0.1, 0.4)]
    good = _points_yaml(cam, GOOD_XY)
    return {
        "three-points": ({"p.yaml": _points_yaml(cam, GOOD_XY[:3])}, ["p.yaml", "3 point(s)"]),
        "collinear": ({"p.yaml": _points_yaml(cam, line)}, ["p.yaml", "all 5 points", "line"]),
        "three-of-four-on-a-line": (
            {"p.yaml": _points_yaml(cam, three)},
            ["p.yaml", "point 1, point 2, point 3", "line"],
        ),
        "duplicate-pixel": (
            {"p.yaml": _points_yaml(cam, GOOD_XY, _set(5, "px", w[1].tolist()))},
            ["p.yaml", "point 6", "same pixel as point 2"],
        ),
        "duplicate-xy": (
            {"p.yaml": _points_yaml(cam, GOOD_XY, _set(3, "xy", [0.0, 0.1]))},
            ["p.yaml", "point 4", "same xy as point 1"],
        ),
        "not-finite": (
            {"p.yaml": good.replace(str(GOOD_XY[2][1]), ".nan", 1)},
            ["p.yaml", "point 3", "not finite"],
        ),
        "absurd-rms": ({"p.yaml": yaml.safe_dump(off)}, ["p.yaml", "px RMS", "point 5 is worst"]),
        "mirrored": (
            {
                "p.yaml": _points_yaml(
                    cam,
                    GOOD_XY,
                    lambda rows: [r.update(xy=list(s)) for r, s in zip(rows, swapped, strict=True)],
                )
            },
            ["p.yaml", "mirrored"],
        ),
        "outside-the-image": (
            {"p.yaml": _points_yaml(cam, GOOD_XY, _set(2, "px", [1030.0, 100.0]))},
            ["p.yaml", "point 3", "outside the 1024x570 image"],
        ),
        "unknown-key": (
            {"p.yaml": _points_yaml(cam, GOOD_XY, _set(0, "uv", [1, 2]))},
            ["p.yaml", "point 1", "unknown key", "uv"],
        ),
        "both-units": (
            {"p.yaml": _points_yaml(cam, GOOD_XY, _set(1, "xy_in", [1, 2]))},
            ["p.yaml", "point 2", "one of"],
        ),
        "not-yaml": ({"p.yaml": "- {px: [1, 2\n"}, ["p.yaml", "not valid YAML"]),
        "a-mapping-of-nothing": ({"p.yaml": "points: []\n"}, ["p.yaml", "unknown key", "points"]),
        "csv-header": ({"p.csv": "u,v,x,z\n1,2,3,4\n"}, ["p.csv", "header", "u,v,x,y"]),
        "csv-not-a-number": (
            {"p.csv": "u,v,x,y\n1,2,3,four\n"},
            ["p.csv", "point 1 (line 2)", "'four' is not a number"],
        ),
        "no-such-file": ({}, ["p.yaml", "no such points file"]),
    }


BAD_POINTS = (
    "three-points", "collinear", "three-of-four-on-a-line", "duplicate-pixel", "duplicate-xy",
    "not-finite", "absurd-rms", "mirrored", "outside-the-image", "unknown-key", "both-units",
    "not-yaml", "a-mapping-of-nothing", "csv-header", "csv-not-a-number", "no-such-file",
)  # fmt: skip


@pytest.fixture(scope="module")
def bad_cases(camera):
    cases = _bad_cases(camera)
    assert set(cases) == set(BAD_POINTS)
    return cases


def _refused(tmp_path, capsys, files, argv, says):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    before = sorted(p.name for p in tmp_path.iterdir())
    status = main([*argv, "--out", str(tmp_path / "m.yaml")])
    err = capsys.readouterr().err.strip()
    assert status == 1, err
    assert len(err.splitlines()) == 1, err
    for word in says:
        assert word in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


@pytest.mark.parametrize("case", BAD_POINTS)
def test_bad_points_are_refused_in_one_line(case, bad_cases, camera, tmp_path, capsys):
    files, says = bad_cases[case]
    camera.save(tmp_path / "camera.yaml")
    name = next(iter(files), "p.yaml")
    argv = [
        "map",
        "--points",
        str(tmp_path / name),
        "--camera-model",
        str(tmp_path / "camera.yaml"),
    ]
    _refused(tmp_path, capsys, files, argv, says)


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--corners", "1,2,3,4,5,6,7", "--size", "1x1"], ["--corners", "8 numbers", "got 7"]),
        (["--corners", "1,2,3,4,5,6,7,x", "--size", "1x1"], ["--corners", "'x' is not a number"]),
        (["--corners", "10,10,900,10,900,500,10,500"], ["--size"]),
        (["--size", "0.5x1.1"], ["--size goes with --corners"]),
        (["--corners", "10,10,900,10,900,500,10,500", "--size", "0.5by1"], ["--size", "0.51x1.07"]),
        (["--corners", "10,10,900,10,900,500,10,500", "--size", "0x1"], ["--size", "> 0"]),
        (["--corners", "10,10,900,10,900,500,10,500", "--size", "0.5x1.1"], ["mirrored"]),
        (["--corners", "10,500,900,500,900,10,10,1200", "--size", "0.5x1.1"],
         ["--corners", "top-left", "outside the 1024x570 image"]),
    ],
)  # fmt: skip
def test_bad_corners_are_refused_in_one_line(extra, says, tmp_path, capsys):
    _refused(tmp_path, capsys, {}, ["map", "--image-size", "1024x570", *extra], says)


def test_the_image_size_comes_from_a_frame_of_the_camera(camera, pf, tmp_path, capsys):
    """No --image-size: one frame of --camera (here a folder of frames) gives it."""
    import cv2

    xy = _grid(pf, 4, 0.01)
    points = _write_points(tmp_path / "p.yaml", _picked(camera, xy), xy)
    for size in ((1024, 570), (640, 356)):
        frames = tmp_path / f"frames{size[0]}"
        frames.mkdir()
        cv2.imwrite(str(frames / "00001.png"), np.zeros((size[1], size[0], 3), np.uint8))
    out = tmp_path / "m.yaml"
    argv = ["map", "--points", points, "--out", str(out)]
    assert main([*argv, "--camera", f"file:{tmp_path / 'frames1024'}"]) == 0
    assert out.exists()
    out.unlink()
    assert main([*argv, "--camera", f"file:{tmp_path / 'frames640'}"]) == 1
    assert "outside the 640x356 image" in capsys.readouterr().err
    assert not out.exists()


def test_no_image_size_and_a_contradicting_one_are_refused(camera, pf, tmp_path, capsys):
    camera.save(tmp_path / "camera.yaml")
    files = {"p.yaml": _points_yaml(camera, GOOD_XY)}
    argv = ["map", "--points", str(tmp_path / "p.yaml")]
    _refused(tmp_path, capsys, files, argv, ["--image-size WxH", "--camera-model"])
    argv += ["--camera-model", str(tmp_path / "camera.yaml"), "--image-size", "854x480"]
    _refused(tmp_path, capsys, {}, argv, ["--image-size 854x480", "1024x570"])


@pytest.mark.parametrize(
    "polygon, says",
    [
        ("[[1, 2], [30, 40]]", ["mask.yaml", "2 point(s)", "at least 3"]),
        ("[[1, 2], [30, 40], [2000, 10]]", ["mask.yaml", "point 3", "outside"]),
        ("[[1, 1], [2, 2], [3, 3]]", ["mask.yaml", "no area"]),
        ("{u: 1}", ["mask.yaml", "list of [u, v]"]),
        ("[[1, 2], [30, .inf], [5, 6]]", ["mask.yaml", "point 2", "not finite"]),
    ],
)
def test_bad_mask_polygons_are_refused_in_one_line(polygon, says, camera, tmp_path, capsys):
    camera.save(tmp_path / "camera.yaml")
    files = {"p.yaml": _points_yaml(camera, GOOD_XY), "mask.yaml": polygon}
    argv = ["map", "--points", str(tmp_path / "p.yaml"), "--camera-model"]
    argv += [str(tmp_path / "camera.yaml"), "--mask-polygon", str(tmp_path / "mask.yaml")]
    _refused(tmp_path, capsys, files, argv, says)


def test_the_corner_names_are_the_help_texts():
    """The order the help text gives is the order corner_points reads."""
    from rig.cli import build_parser

    map_help = build_parser()._subparsers._group_actions[0].choices["map"].format_help()
    flat = "".join(map_help.split())  # argparse may wrap at a name's hyphen
    positions = [flat.index(name) for name in CORNER_NAMES]
    assert positions == sorted(positions)
