"""A user's own labelled frames: images paired with YOLO txt labels, validated strictly.

YOLO txt is what CVAT ("YOLO 1.1"), Label Studio and Roboflow export: one file per image,
named by the image's stem, one line per object ``class cx cy w h`` with all four normalised
to the image's width and height; an empty file is a frame without a ball. Only class 0 (the
ball) is scored. The images and labels may share one folder (CVAT's ``obj_train_data``) or
sit in two (Label Studio's and Roboflow's ``images/`` and ``labels/``).

Every problem is a :class:`LabelError` of one line that names the file and what is wrong:
a malformed line, another class, a box outside the image, an image that does not decode,
an image with no label or a label with no image, images of different sizes.

A video and its labels (:func:`load_video_set`): CVAT's "YOLO 1.1" export of a video task
names each label by its frame number (``frame_000123.txt``, counted from 0); the labelled
frames are decoded from the video and kept losslessly, so that they are scored as the
camera's decoder gave them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
# Label Studio and darknet write the class names beside the labels: not a frame's label.
CLASS_NAME_FILES = ("classes.txt",)
BALL_CLASS = 0
# Labelling tools round the normalised numbers (6 decimals) and clip boxes to the image:
# an edge up to half a pixel outside is the rounding, not a box outside the image.
_EDGE_SLACK_PX = 0.5


class LabelError(ValueError):
    """A labelled set that cannot be scored; the message is one line naming the file."""


@dataclass(frozen=True)
class Box:
    """A labelled ball in pixels: the box centre (u, v) and its width and height."""

    cx: float
    cy: float
    w: float
    h: float

    @property
    def centre(self) -> tuple[float, float]:
        return (self.cx, self.cy)


@dataclass(frozen=True)
class LabelledFrame:
    """One image, its label file and the balls labelled in it (none: an empty frame)."""

    name: str  # the shared file stem
    image: Path
    label: Path
    boxes: tuple[Box, ...]
    where: str = ""  # where the frame came from, when ``image`` is a copy (video.mp4#123)

    @property
    def has_ball(self) -> bool:
        return bool(self.boxes)


@dataclass(frozen=True)
class LabelledSet:
    """Every labelled frame of a folder pair, in file-name order, all of ``shape`` (H, W)."""

    frames: tuple[LabelledFrame, ...]
    shape: tuple[int, int]

    @property
    def empty(self) -> list[LabelledFrame]:
        """The frames without a ball (the background can be fitted on them)."""
        return [f for f in self.frames if not f.has_ball]

    @property
    def with_ball(self) -> list[LabelledFrame]:
        return [f for f in self.frames if f.has_ball]

    def label_radius_px(self) -> float | None:
        """The median half of the shorter side of the labelled boxes (a streak's short side
        is the ball's diameter); None without a labelled ball."""
        sides = [min(b.w, b.h) for f in self.frames for b in f.boxes]
        return float(np.median(sides)) / 2 if sides else None


def read_image(path: Path) -> np.ndarray:
    """The colour image (H, W, 3) uint8 BGR at ``path``; a LabelError when it does not
    decode. EXIF orientation is applied, as the browsers that labelling tools run in do."""
    try:
        data = np.fromfile(path, np.uint8)  # imread cannot say why it fails; this can
    except OSError as e:
        raise LabelError(f"{path}: cannot be read ({e.strerror})") from None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        raise LabelError(f"{path}: does not decode as an image (damaged or not an image)")
    return image


def parse_label(path: Path, width: int, height: int) -> tuple[Box, ...]:
    """The balls of the YOLO txt label ``path`` of an image ``width`` x ``height`` px, in
    pixels; a LabelError names the line that is malformed, of another class or outside."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")  # Windows tools may add a BOM
    except (OSError, UnicodeDecodeError) as e:
        raise LabelError(f"{path}: cannot be read as text ({e})") from None
    boxes = []
    slack_u, slack_v = _EDGE_SLACK_PX / width, _EDGE_SLACK_PX / height
    for n, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        where = f"{path} line {n}"
        if len(fields) != 5:
            raise LabelError(
                f"{where}: {len(fields)} fields, a YOLO box is 'class cx cy w h' (5); export "
                "boxes as YOLO txt, not polygons or another format"
            )
        try:
            cls = int(fields[0])
        except ValueError:
            raise LabelError(f"{where}: class {fields[0]!r} is not an integer") from None
        if cls != BALL_CLASS:
            raise LabelError(
                f"{where}: class {cls}, but only class {BALL_CLASS} (the ball) is scored: "
                "label the ball as the first and only class"
            )
        try:
            cx, cy, w, h = (float(v) for v in fields[1:])
        except ValueError:
            raise LabelError(f"{where}: 'cx cy w h' must be numbers, got {fields[1:]}") from None
        if not all(math.isfinite(v) for v in (cx, cy, w, h)) or w <= 0 or h <= 0:
            raise LabelError(f"{where}: the box needs finite numbers and w, h > 0")
        if (cx - w / 2 < -slack_u or cx + w / 2 > 1 + slack_u or cy - h / 2 < -slack_v
                or cy + h / 2 > 1 + slack_v):  # fmt: skip
            raise LabelError(
                f"{where}: box (cx {cx:g}, cy {cy:g}, w {w:g}, h {h:g}) reaches outside the "
                "image: YOLO numbers are fractions 0-1 of the image's width and height"
            )
        boxes.append(Box(cx * width, cy * height, w * width, h * height))
    return tuple(boxes)


def _images(folder: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES:
            if p.stem in out:
                raise LabelError(
                    f"{p}: another image has the same name stem ({out[p.stem].name}), so a "
                    "label cannot say which it belongs to: keep one"
                )
            out[p.stem] = p
    return out


def _labels(folder: Path) -> dict[str, Path]:
    return {
        p.stem: p
        for p in sorted(folder.iterdir())
        if p.is_file() and p.suffix.lower() == ".txt" and p.name not in CLASS_NAME_FILES
    }


def _folder(path: Path, flag: str) -> Path:
    path = Path(path)
    if not path.is_dir():
        what = "is a file" if path.exists() else "does not exist"
        raise LabelError(f"{flag} {path}: {what}; name the folder that holds them")
    return path


def load_labelled_set(images: Path, labels: Path) -> LabelledSet:
    """Pair the images of folder ``images`` with the labels of folder ``labels`` by file
    stem, decode every image and parse every label; a LabelError (one line) on the first
    problem. Frames come in file-name order (a video's frame numbers, zero-padded)."""
    images, labels = _folder(images, "--images"), _folder(labels, "--labels")
    imgs, labs = _images(images), _labels(labels)
    if not imgs:
        raise LabelError(f"--images {images}: no images ({', '.join(IMAGE_SUFFIXES)}) in it")
    for stem, path in imgs.items():
        if stem not in labs:
            raise LabelError(
                f"{path}: no label {stem}.txt in {labels}: export every frame, an empty file "
                "for a frame without a ball"
            )
    for stem, path in labs.items():
        if stem not in imgs:
            raise LabelError(f"{path}: a label with no image {stem}.* in {images}")
    frames, shape, first = [], None, None
    for stem in sorted(imgs):
        image = read_image(imgs[stem])
        h, w = image.shape[:2]
        if shape is None:
            shape, first = (h, w), imgs[stem]
        elif (h, w) != shape:
            raise LabelError(
                f"{imgs[stem]}: {w}x{h} px, but {first.name} is {shape[1]}x{shape[0]}: every "
                "frame must come from the same camera at the same size"
            )
        frames.append(LabelledFrame(stem, imgs[stem], labs[stem], parse_label(labs[stem], w, h)))
    return LabelledSet(tuple(frames), shape)


VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm")
_FRAME_NUMBER = re.compile(r"(\d+)$")


def _frame_numbers(labels: dict[str, Path]) -> dict[int, str]:
    """Frame number -> label stem: the digits that end each stem (CVAT's frame_000123)."""
    out: dict[int, str] = {}
    for stem, path in labels.items():
        m = _FRAME_NUMBER.search(stem)
        if m is None:
            raise LabelError(
                f"{path}: no frame number at the end of its name: with --video, labels are "
                "named by the frame they label, counted from 0 (CVAT: frame_000123.txt)"
            )
        k = int(m.group(1))
        if k in out:
            raise LabelError(f"{path}: labels frame {k}, as {out[k]}.txt does: keep one")
        out[k] = stem
    return out


def load_video_set(video: Path, labels: Path, store: Path) -> LabelledSet:
    """The frames of ``video`` that folder ``labels`` labels (by frame number, see the
    module doc), decoded in order and written as PNG into folder ``store`` (a scratch
    folder the caller owns), each label parsed; a LabelError (one line) on the first
    problem: a video that does not open, a label past its last frame, a bad label."""
    video, labels = Path(video), _folder(labels, "--labels")
    if not video.is_file():
        what = "is a folder (give --images for frames)" if video.is_dir() else "does not exist"
        raise LabelError(f"--video {video}: {what}")
    labs = _labels(labels)
    if not labs:
        raise LabelError(f"--labels {labels}: no .txt labels in it")
    wanted = _frame_numbers(labs)
    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise LabelError(
                f"--video {video}: does not open as a video (OpenCV reads "
                f"{', '.join(VIDEO_SUFFIXES)} and more); or extract frames and give --images"
            )
        frames, shape, k, last = [], None, 0, max(wanted)
        while k <= last:
            ok, image = cap.read()
            if not ok:
                stem = wanted[min(i for i in wanted if i >= k)]
                raise LabelError(
                    f"{labs[stem]}: labels frame {_FRAME_NUMBER.search(stem).group(1)}, but "
                    f"{video.name} has {k} frames (counted from 0)"
                )
            if k in wanted:
                stem = wanted[k]
                h, w = image.shape[:2]
                shape = shape or (h, w)
                path = Path(store) / f"{stem}.png"
                if not cv2.imwrite(str(path), image):
                    raise LabelError(f"{path}: cannot be written (is the scratch folder full?)")
                frames.append(
                    LabelledFrame(
                        stem, path, labs[stem], parse_label(labs[stem], w, h), f"{video}#{k}"
                    )
                )
            k += 1
    finally:
        cap.release()
    frames.sort(key=lambda f: f.name)
    return LabelledSet(tuple(frames), shape)
