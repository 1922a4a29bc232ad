"""``rig track-eval`` on a labelled set made the way a user has one: frames of the synthetic
camera saved as JPEG (a phone's export), YOLO txt labels written from the true ball centre
and its pixel radius, empty label files for the frames without a ball. The scores are
checked against that truth, and every bad input is refused in one line with nothing
written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.camera.mapping import PlayfieldMapping
from pipeline.camera.synthetic import SyntheticCamera, SyntheticCameraParams
from pipeline.vision.labels import LabelError, load_labelled_set, parse_label
from pipeline.vision.track_eval import MIN_EMPTY, folds, tolerance_px
from pipeline.vision.tracker import geometry_from_mask, geometry_from_playfield
from rig.cli import main

ROOT = Path(__file__).resolve().parents[1]
PARAMS = str(ROOT / "params.yaml")
W, H = 512, 285
N_BALL, N_EMPTY = 20, 24


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """(root folder with images/ and labels/, truth {stem: (u, v) or None}, radius px)."""
    root = tmp_path_factory.mktemp("labelled")
    cam = SyntheticCamera("default", SyntheticCameraParams(width=W, height=H), seed=5)
    mapping = PlayfieldMapping.from_pose(cam.model)
    radius = geometry_from_playfield(cam.pf, mapping, (H, W)).ball_radius_px
    rng = np.random.default_rng(1)
    t = cam.pf.table
    # Empty frames 0.7 s apart: the lamps blink through their states, as over a video.
    frames = [(f.image, None) for f in cam.empty_frames(N_EMPTY, seed=3, period_s=0.7)]
    for _ in range(N_BALL):
        x = rng.uniform(t.x_min + 0.05, t.x_max - 0.05)
        y = rng.uniform(t.y_min + 0.15, t.y_max - 0.05)
        f = cam.ball_frame((x, y, 0.0, 0.0), float(rng.uniform(0, 60)))
        frames.append((f.image, f.truth.ball_uv))
    (root / "images").mkdir()
    (root / "labels").mkdir()
    truth = {}
    for k, j in enumerate(rng.permutation(len(frames))):  # shuffled, as a sample of a video
        image, uv = frames[j]
        stem = f"{k:05d}"
        cv2.imwrite(str(root / "images" / f"{stem}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        line = "" if uv is None else yolo_line(uv, radius)
        (root / "labels" / f"{stem}.txt").write_text(line)
        truth[stem] = uv
    return root, truth, radius


def yolo_line(uv, radius: float, cls: int = 0) -> str:
    d = 2 * radius
    return f"{cls} {uv[0] / W:.6f} {uv[1] / H:.6f} {d / W:.6f} {d / H:.6f}\n"


def copy_set(labelled, dest: Path) -> Path:
    shutil.copytree(labelled[0], dest)
    return dest


def track_eval(root: Path, out: Path, *extra: str) -> int:
    argv = ["track-eval", "--images", str(root / "images"), "--labels", str(root / "labels")]
    return main([*argv, "--ball-radius", "7", "--out", str(out), "--params", PARAMS, *extra])


def read(out: Path) -> dict:
    return json.loads((out / "track_eval.json").read_text())


@pytest.fixture(scope="module")
def first_run(labelled, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    assert track_eval(labelled[0], out) == 0
    return out, read(out)


def test_scores_agree_with_the_rendered_truth(labelled, first_run):
    _, truth, radius = labelled
    out, doc = first_run
    s = doc["summary"]
    frames = {f["name"]: f for f in doc["frames"]}
    assert s["frames"] == N_BALL + N_EMPTY == len(frames)
    assert (s["frames_with_ball"], s["frames_without_ball"]) == (N_BALL, N_EMPTY)
    assert s["tp"] + s["fn"] == N_BALL
    assert s["recall"] == s["tp"] / N_BALL
    assert s["detections"] == sum(f["found"] for f in frames.values())
    assert s["tp"] > 0, "the tracker found no ball at all: nothing below is tested"
    assert s["precision"] == s["tp"] / s["detections"]
    for stem, f in frames.items():
        if f["outcome"] == "TP":  # on the true ball: the rendered centre, not only the label
            assert np.hypot(f["uv"][0] - truth[stem][0], f["uv"][1] - truth[stem][1]) < radius
            assert f["error_px"] <= f["tolerance_px"] == pytest.approx(max(radius, 7.0))
        assert (f["outcome"] in ("TP", "FN", "FN+FP")) == (truth[stem] is not None)
    errors = [f["error_px"] for f in frames.values() if f["outcome"] == "TP"]
    assert s["median_error_px"] == pytest.approx(float(np.median(errors)))
    png = cv2.imread(str(out / "track_eval_sheet.png"))
    assert png is not None and png.shape[1] > 0


def test_empty_frames_are_scored_by_the_fold_that_did_not_fit_on_them(labelled, first_run):
    _, doc = first_run
    lset = load_labelled_set(labelled[0] / "images", labelled[0] / "labels")
    a, b = folds(lset.empty)
    by_name = {f["name"]: f["model"] for f in doc["frames"]}
    assert {by_name[f.name] for f in a} == {"fold 1"}  # fitted on b
    assert {by_name[f.name] for f in b} == {"fold 2"}
    assert {by_name[f.name] for f in lset.with_ball} == {"all empty"}


def test_a_wrong_label_turns_a_hit_into_a_miss_and_a_false_detection(labelled, first_run, tmp_path):
    _, doc = first_run
    hit = next(f for f in doc["frames"] if f["outcome"] == "TP")
    root = copy_set(labelled, tmp_path / "set")
    u, v = labelled[1][hit["name"]]
    moved = (u + 40 if u < W / 2 else u - 40, v)  # a ball's width is ~14 px: far off
    (root / "labels" / f"{hit['name']}.txt").write_text(yolo_line(moved, labelled[2]))
    out = tmp_path / "out"
    assert track_eval(root, out) == 0
    again = read(out)
    frames = {f["name"]: f for f in again["frames"]}
    assert frames[hit["name"]]["outcome"] == "FN+FP"
    before, after = doc["summary"], again["summary"]
    assert after["tp"] == before["tp"] - 1
    assert after["fn"] == before["fn"] + 1
    assert after["fp"] == before["fp"] + 1
    others = {f["name"]: f["outcome"] for f in doc["frames"] if f["name"] != hit["name"]}
    assert others == {n: f["outcome"] for n, f in frames.items() if n != hit["name"]}


def test_a_given_background_and_a_mapping_with_its_mask(labelled, tmp_path, capsys):
    from pipeline.profile import load_profile
    from pipeline.vision.background import BackgroundParams, fit_backgrounds
    from pipeline.vision.labels import read_image

    root, _, radius = labelled
    lset = load_labelled_set(root / "images", root / "labels")
    gi = load_profile(PARAMS).perception.gi_compensation
    empty = np.stack([read_image(f.image) for f in lset.empty])
    fit_backgrounds(empty, BackgroundParams(), gi)[0].save(tmp_path / "bg.npz")
    cam = SyntheticCamera("default", SyntheticCameraParams(width=W, height=H), seed=5)
    mapping = PlayfieldMapping.from_pose(cam.model)
    # `rig map --mask-polygon` keeps the user's polygon in the mapping: the left half here.
    mapping.mask_polygon = np.array([[0, 0], [W // 2, 0], [W // 2, H], [0, H]], np.float64)
    mapping.save(tmp_path / "mapping.yaml")
    out = tmp_path / "out"
    argv = ["track-eval", "--images", str(root / "images"), "--labels", str(root / "labels")]
    argv += ["--background", str(tmp_path / "bg.npz"), "--mapping", str(tmp_path / "mapping.yaml")]
    argv += ["--playfield", "default", "--out", str(out), "--params", PARAMS]
    assert main(argv) == 0
    doc = read(out)
    assert {f["model"] for f in doc["frames"]} == {"given"}
    assert doc["settings"]["ball_radius_px"] == pytest.approx(radius)  # from the mapping
    found = [f["uv"] for f in doc["frames"] if f["found"]]
    assert found and all(u <= W / 2 for u, _ in found)  # nothing outside the mask
    assert "recall" in capsys.readouterr().out


def test_images_and_labels_may_share_a_folder(labelled, tmp_path):
    both = tmp_path / "obj_train_data"  # CVAT's YOLO 1.1 export
    shutil.copytree(labelled[0] / "images", both)
    for p in (labelled[0] / "labels").iterdir():
        shutil.copy(p, both / p.name)
    (both / "classes.txt").write_text("ball\n")  # Label Studio's class names: not a label
    lset = load_labelled_set(both, both)
    assert len(lset.frames) == N_BALL + N_EMPTY and lset.shape == (H, W)
    assert len(lset.empty) == N_EMPTY


def test_sequence_mog2_and_a_mask_through_the_real_command(labelled, tmp_path):
    mask = tmp_path / "mask.yaml"
    mask.write_text(f"[[{W // 2}, 0], [{W}, 0], [{W}, {H}], [{W // 2}, {H}]]\n")  # right half
    out = tmp_path / "out"
    root = labelled[0]
    argv = [
        str(ROOT / ".venv" / "bin" / "rig") if (ROOT / ".venv/bin/rig").exists() else "rig",
        "track-eval", "--images", str(root / "images"), "--labels", str(root / "labels"),
        "--ball-radius", "7", "--mask", str(mask), "--method", "mog2", "--sequence",
        "--out", str(out), "--params", PARAMS,
    ]  # fmt: skip
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    run = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "recall" in run.stdout and str(out / "track_eval_sheet.png") in run.stdout
    doc = read(out)
    assert doc["settings"]["method"] == "mog2" and doc["settings"]["sequence"] is True
    assert doc["summary"]["frames"] == N_BALL + N_EMPTY
    assert all(f["uv"][0] >= W / 2 for f in doc["frames"] if f["found"])


def test_tolerance_and_generic_geometry():
    assert tolerance_px(14, 14, 7) == 7
    assert tolerance_px(40, 14, 7) == 20  # a streak: anywhere along it
    geo = geometry_from_mask((100, 200), 5.0, np.array([[10, 10], [50, 10], [50, 60]]))
    assert geo.fixed_mask[20, 40] == 255 and geo.fixed_mask[80, 150] == 0
    assert geometry_from_mask((100, 200), 5.0).fixed_mask.all()
    assert geo.flippers == []


def test_label_parsing(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("0 0.5 0.25 0.1 0.2\n\n")
    (box,) = parse_label(p, 200, 100)
    assert (box.cx, box.cy, box.w, box.h) == pytest.approx((100, 25, 20, 20))
    p.write_text("0 0.9999 0.5 0.0002 0.1\n")  # an edge rounded past 1 by half a pixel
    assert len(parse_label(p, 200, 100)) == 1
    p.write_text("0 0.95 0.5 0.2 0.1\n")
    with pytest.raises(LabelError, match="outside"):
        parse_label(p, 200, 100)


# --- bad inputs: one line naming the file, non-zero exit, nothing written ---------------
def _break(kind: str, root: Path) -> str | None:
    """Break ``root``'s set as ``kind`` says; returns the stem the refusal must name."""
    labels, images = root / "labels", root / "images"
    ball = next(p for p in sorted(labels.iterdir()) if p.read_text())
    empty = [p for p in sorted(labels.iterdir()) if not p.read_text()]
    if kind == "outside":
        ball.write_text("0 0.98 0.5 0.1 0.1\n")
    elif kind == "class":
        ball.write_text("1 0.5 0.5 0.03 0.05\n")
    elif kind == "malformed":
        ball.write_text("0 0.5 0.5 0.03\n")
    elif kind == "not_numbers":
        ball.write_text("0 0.5 half 0.03 0.05\n")
    elif kind == "undecodable":
        (images / f"{ball.stem}.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    elif kind == "label_without_image":
        (images / f"{ball.stem}.jpg").unlink()
    elif kind == "image_without_label":
        ball.unlink()
    elif kind == "sizes":  # the last one: the first frame's size is the set's
        last = sorted(images.iterdir())[-1]
        cv2.imwrite(str(last), cv2.resize(cv2.imread(str(last)), (W // 2, H // 2)))
        return last.stem
    elif kind == "few_empty":
        for p in empty[MIN_EMPTY - 3 :]:
            p.unlink()
            (images / f"{p.stem}.jpg").unlink()
        return None
    return ball.stem


BAD_LABELS = {
    "outside": "reaches outside the image",
    "class": "class 1",
    "malformed": "4 fields",
    "not_numbers": "must be numbers",
    "undecodable": "does not decode",
    "label_without_image": "a label with no image",
    "image_without_label": "no label",
    "sizes": "same size",
    "few_empty": f"--labels {{}}: empty label files (frames without a ball): 17, but fitting "
    f"the background needs at least {MIN_EMPTY}",
}


def _refused(capsys, rc: int, says: str, out: Path, name: str | None = None) -> None:
    err = capsys.readouterr().err
    assert rc != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rig track-eval: ") and says in lines[0], lines[0]
    if name is not None:
        assert name in lines[0]
    assert not out.exists(), "a refused run wrote its output folder"


@pytest.mark.parametrize("kind", sorted(BAD_LABELS))
def test_bad_labelled_sets_are_refused(kind, labelled, tmp_path, capsys):
    root = copy_set(labelled, tmp_path / "set")
    stem = _break(kind, root)
    out = tmp_path / "out"
    says = BAD_LABELS[kind].format(root / "labels")
    _refused(capsys, track_eval(root, out), says, out, stem)


def test_bad_flags_are_refused(labelled, tmp_path, capsys):
    root = labelled[0]
    out = tmp_path / "out"
    argv = ["track-eval", "--images", str(root / "images"), "--labels", str(root / "labels"),
            "--params", PARAMS, "--out", str(out)]  # fmt: skip
    _refused(capsys, main(argv), "--ball-radius PX is needed (your labelled boxes say about", out)
    bad_mask = tmp_path / "mask.yaml"
    for text, says in (
        ("[[0, 0], [10, 0]]", "a polygon needs at least 3"),
        ("[[0, 0], [0.5, 0.5], [1, 0], [9000, 3]]", "point 4: pixel [9000, 3] is outside"),
        ("[[0, 0], [10, 0], 'x']", "point 3"),
        ("{u: 3}", "a list of [u, v]"),
    ):
        bad_mask.write_text(text)
        rc = main([*argv, "--ball-radius", "7", "--mask", str(bad_mask)])
        _refused(capsys, rc, says, out, str(bad_mask))
    small = tmp_path / "small.npz"
    from pipeline.vision.background import AveragingBackground

    AveragingBackground.fit(np.zeros((2, 50, 60, 3), np.uint8)).save(small)
    rc = main([*argv, "--ball-radius", "7", "--background", str(small)])
    _refused(capsys, rc, "is 60x50 but the frames are 512x285", out)
    rc = main([*argv, "--ball-radius", "7", "--images", str(tmp_path / "nowhere")])
    _refused(capsys, rc, "does not exist", out, str(tmp_path / "nowhere"))
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for dest, says in ((a_file, "is a file; name a folder"), (a_file / "out", "is a file, so")):
        rc = main([*argv[:-1], str(dest), "--ball-radius", "7"])
        _refused(capsys, rc, says, out)
    assert a_file.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0 if hasattr(os, "geteuid") else True,
                    reason="root writes into read-only folders")  # fmt: skip
def test_an_unwritable_out_folder_is_refused(labelled, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        rc = track_eval(labelled[0], locked / "out")
        _refused(capsys, rc, "is not writable", locked / "out")
    finally:
        locked.chmod(0o755)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


def _as_video(labelled, dest: Path) -> tuple[Path, Path, Path]:
    """The labelled set as a video (MJPG .avi, frames in file-name order) with its labels
    renamed by frame number as CVAT exports a video task, and the frames as that video's
    decoder gives them back, as a folder of PNGs with the same labels (the --images twin)."""
    root = labelled[0]
    names = sorted(p.stem for p in (root / "images").iterdir())
    video, labels, twin = dest / "game.avi", dest / "labels", dest / "decoded"
    labels.mkdir(parents=True)
    twin.mkdir()
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    assert writer.isOpened()
    for k, stem in enumerate(names):
        writer.write(cv2.imread(str(root / "images" / f"{stem}.jpg")))
        shutil.copy(root / "labels" / f"{stem}.txt", labels / f"frame_{k:06d}.txt")
    writer.release()
    cap = cv2.VideoCapture(str(video))
    for k in range(len(names)):
        ok, image = cap.read()
        assert ok
        cv2.imwrite(str(twin / f"frame_{k:06d}.png"), image)
        shutil.copy(labels / f"frame_{k:06d}.txt", twin / f"frame_{k:06d}.txt")
    cap.release()
    return video, labels, twin


def test_a_video_is_scored_as_its_decoded_frames(labelled, tmp_path, capsys):
    video, labels, twin = _as_video(labelled, tmp_path)
    # Five frames with a ball left unlabelled: only the labelled ones are scored.
    dropped = [p for p in sorted(labels.iterdir()) if p.read_text()][:5]
    for p in dropped:
        p.unlink()
        (twin / p.name).unlink()
        (twin / f"{p.stem}.png").unlink()
    base = ["track-eval", "--ball-radius", "7", "--params", PARAMS]
    rc = main([*base, "--video", str(video), "--labels", str(labels), "--out", str(tmp_path / "v")])
    assert rc == 0
    assert f"rig track-eval: {N_BALL + N_EMPTY - 5} frames " in capsys.readouterr().out
    rc = main([*base, "--images", str(twin), "--labels", str(twin), "--out", str(tmp_path / "i")])
    assert rc == 0
    v, i = read(tmp_path / "v"), read(tmp_path / "i")
    assert v["summary"] == i["summary"] and v["summary"]["tp"] > 0
    kept = sorted(int(p.stem[6:]) for p in labels.iterdir())
    assert [f["image"] for f in v["frames"]] == [f"{video}#{k}" for k in kept]
    assert (tmp_path / "v" / "track_eval_sheet.png").is_file()


def test_bad_videos_are_refused(labelled, tmp_path, capsys):
    video, labels, _ = _as_video(labelled, tmp_path)
    base = ["track-eval", "--ball-radius", "7", "--params", PARAMS, "--labels", str(labels)]
    out = tmp_path / "out"
    (labels / "frame_000999.txt").write_text("")
    rc = main([*base, "--video", str(video), "--out", str(out)])
    _refused(capsys, rc, f"labels frame 000999, but game.avi has {N_BALL + N_EMPTY} frames", out)
    (labels / "frame_000999.txt").unlink()
    (labels / "notes.txt").write_text("")
    rc = main([*base, "--video", str(video), "--out", str(out)])
    _refused(capsys, rc, "notes.txt: no frame number at the end of its name", out)
    (labels / "notes.txt").unlink()
    text = tmp_path / "not_a_video.mp4"
    text.write_text("hello")
    rc = main([*base, "--video", str(text), "--out", str(out)])
    _refused(capsys, rc, "does not open as a video", out)
    rc = main([*base, "--video", str(video), "--images", str(labels), "--out", str(out)])
    _refused(capsys, rc, "--images DIR or as --video FILE (one of them)", out)
