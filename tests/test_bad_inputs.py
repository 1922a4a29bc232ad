"""The bad-input table (issue 20): every rig command and every stage against a catalogue of
bad inputs, each refused the same way.

A case is a command line and the files it finds in its own empty workspace (a copy of the
project's params.yaml, plus what the case writes: a garbled params file, a 5 m flipper, a
truncated bundle, ...). Each case must:

- exit non-zero;
- print one or two lines on stderr, naming the file, flag or key and what is allowed (the
  case's ``says``), and no traceback;
- write nothing: the workspace is the same, file for file, before and after.

The cases run in-process through the same ``main`` the console scripts call (``rig`` and
``python -m stages.NAME``), which keeps the ~200 of them within seconds; an exception that
escapes ``main`` is printed as the interpreter would print it, so it fails the case as a
traceback. ``test_the_real_entry_points`` (slow) runs one case of every program as a real
subprocess, and ``PINBALL_BAD_INPUTS_SUBPROCESS=1`` runs the whole table that way.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"
DEFAULT_PLAYFIELD = ROOT / "playfields" / "default.yaml"
PHOTOS = ROOT / "tests" / "data" / "charuco-opencv-tutorial"
SUBPROCESS = os.environ.get("PINBALL_BAD_INPUTS_SUBPROCESS") == "1"
TIMEOUT_S = float(os.environ.get("PINBALL_BAD_INPUTS_TIMEOUT", "120"))
DIR = object()  # a files entry: make this path a folder
PNG = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4  # a picture where text is expected


def _small_png(path: Path, shared) -> None:
    """A real 64x48 grey frame (``rig track-eval``'s images)."""
    import cv2

    cv2.imwrite(str(path), np.full((48, 64, 3), 90, np.uint8))


@dataclass(frozen=True)
class Case:
    """One bad input: ``program`` is ``rig`` or a stage name; ``files`` are written into the
    case's workspace first (text, bytes, DIR, or ``callable(path, shared)``); ``needs`` names
    the shared artefacts it copies in (see :class:`Shared`)."""

    id: str
    program: str
    argv: tuple[str, ...]
    says: tuple[str, ...]
    files: dict = field(default_factory=dict)
    needs: tuple[str, ...] = ()
    slow: bool = False


# -- the files of the catalogue --------------------------------------------------------------


def _set(doc: dict, dotted: str, value) -> dict:
    *parents, last = dotted.split(".")
    node = doc
    for p in parents:
        node = node[p]
    node[last] = value
    return doc


def _rename(doc: dict, dotted: str, new: str) -> dict:
    *parents, last = dotted.split(".")
    node = doc
    for p in parents:
        node = node[p]
    node[new] = node.pop(last)
    return doc


def edited(base: Path, sets: dict | None = None, renames: dict | None = None, drop=()) -> str:
    """The YAML of ``base`` with dotted keys set, renamed or dropped."""
    doc = yaml.safe_load(base.read_text())
    for k, v in (sets or {}).items():
        _set(doc, k, v)
    for k, v in (renames or {}).items():
        _rename(doc, k, v)
    for k in drop:
        *parents, last = k.split(".")
        node = doc
        for p in parents:
            node = node[p]
        del node[last]
    return yaml.safe_dump(doc, sort_keys=False)


def params(sets=None, renames=None, drop=()) -> str:
    """The project's params.yaml, edited."""
    return edited(PARAMS, sets, renames, drop)


def playfield(sets=None, renames=None, drop=()) -> str:
    """The default playfield, edited."""
    return edited(DEFAULT_PLAYFIELD, sets, renames, drop)


GARBLED_YAML = "loop: [camera_hz: 50\n  lead: {\n"
LIST_YAML = "- loop\n- collect\n"

# A params file every program reads (--params FILE): garbled, list-shaped, missing, a folder,
# binary; the stages refuse each the same way.
PARAMS_FILES = {
    "garbled": ({"bad.yaml": GARBLED_YAML}, ("bad.yaml", "not valid YAML")),
    "list": ({"bad.yaml": LIST_YAML}, ("bad.yaml", "mapping of sections", "list")),
    "missing": ({}, ("bad.yaml", "no such params file")),
    "folder": ({"bad.yaml": DIR}, ("bad.yaml", "folder")),
    "binary": ({"bad.yaml": PNG}, ("bad.yaml",)),
}

# Playfield files for --playfield FILE: each with what the refusal must name.
PLAYFIELDS = {
    "flipper_5m": (playfield({"flippers.left.length": 5.0}), ("pf.yaml", "flippers.left")),
    "misspelt_key": (
        playfield(renames={"table.incline_deg": "incline_dgree"}),
        ("pf.yaml", "table.incline_dgree", "did you mean 'incline_deg'"),
    ),
    "negative_width": (
        playfield({"table.width": -0.514}),
        ("pf.yaml", "table.width", "greater than 0"),
    ),
    "width_not_a_number": (
        playfield({"table.width": "wide"}),
        ("pf.yaml", "table.width", "valid number"),
    ),
    "dt_half_second": (
        playfield({"physics.dt": 0.5}),
        ("pf.yaml", "physics.dt", "less than or equal to 0.001"),
    ),
    "ball_bigger_than_bat": (
        playfield({"ball.radius": 0.2}),
        ("pf.yaml", "ball.radius"),
    ),
    "garbled": ("table: [width: 1\n  x: {\n", ("pf.yaml", "not valid YAML")),
    "empty": ("", ("pf.yaml", "mapping", "NoneType")),
    "list": ("- table\n- flippers\n", ("pf.yaml", "mapping", "list")),
    "binary": (PNG, ("pf.yaml",)),
    "folder": (DIR, ("pf.yaml", "folder")),
}
SHIPPED = ("nope", "shipped playfields", "default", "wide_body")


def _pf_case(program, id, argv, kind, needs=()):
    content, says = PLAYFIELDS[kind]
    return Case(
        f"rig.{id}", program, (*argv, "--playfield", "pf.yaml"), says, {"pf.yaml": content}, needs
    )


def _truncated(src: Callable[[object], Path], fraction: float = 0.5):
    """A files entry: the first ``fraction`` of a shared artefact."""

    def write(path: Path, shared) -> None:
        data = src(shared).read_bytes()
        path.write_bytes(data[: int(len(data) * fraction)])

    return write


def _copied(src: Callable[[object], Path]):
    def write(path: Path, shared) -> None:
        import shutil

        s = src(shared)
        if s.is_dir():
            shutil.copytree(s, path)
        else:
            shutil.copy(s, path)

    return write


def _npz(**arrays):
    def write(path: Path, shared) -> None:
        with open(path, "wb") as f:
            np.savez(f, **arrays)

    return write


def _pickle(path: Path, shared) -> None:
    import pickle

    path.write_bytes(pickle.dumps({"predictor": "not really"}))


def _cut_recording(path: Path, shared) -> None:
    import shutil

    shutil.copytree(shared.recording, path)
    mcap = path / "recording.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    (path / "summary.json").unlink()


def _labels(n_per_start: int = 10):
    """datasets/labels/shots.parquet: n labelled train shots per start (synthetic z_F and
    launch lines; enough for the stages' checks, which come before any fit)."""

    def write(path: Path, shared) -> None:
        import pandas as pd

        from pipeline.profile import load_profile
        from pipeline.shots.schema import SHOTS, STARTS
        from stages.label import PROFILE_KEY, write_parquet

        rng = np.random.default_rng(0)
        rows = []
        for si, start in enumerate(STARTS):
            for k in range(n_per_start):
                z = rng.normal(size=6)
                rows.append(
                    {
                        "shot_id": si * n_per_start + k,
                        "split": "train",
                        "start": start,
                        "seed": k,
                        "flip_time": 1.0,
                        "flip_delay": 0.001,
                        "x_F": z[0],
                        "y_F": z[1],
                        "xdot_F": z[2],
                        "ydot_F": z[3],
                        "beta1": z[4],
                        "beta0": z[5],
                        "launch_points": 5,
                        "flags": "",
                    }
                )
        meta = {PROFILE_KEY: load_profile(PARAMS).model_dump_json().encode()}
        write_parquet(path, pd.DataFrame(rows, columns=SHOTS.names), SHOTS, meta)

    return write


LABELS = "datasets/labels/shots.parquet"
BEST = "datasets/tune/best.json"
MLP = "datasets/models/mlp.npz"


# -- the catalogue ---------------------------------------------------------------------------


def rig_cases() -> list[Case]:
    """Every rig command's bad inputs."""
    c: list[Case] = []

    def add(id, argv, says, files=None, needs=(), slow=False):
        c.append(
            Case(f"rig.{id}", "rig", tuple(argv), tuple(says), files or {}, tuple(needs), slow)
        )

    # No command / an unknown one.
    add("unknown-command", ["fly"], ["fly", "invalid choice", "play"])

    # play
    play = ["play", "--headless", "--seconds", "1"]
    add("play-speed-0", [*play, "--speed", "0"], ["--speed", "> 0"])
    add("play-speed-nan", [*play, "--speed", "nan"], ["--speed", "> 0"])
    add("play-seconds-negative", ["play", "--headless", "--seconds", "-1"], ["--seconds", "> 0"])
    add("play-seed-word", [*play, "--seed", "abc"], ["--seed", "abc"])
    add("play-playfield-unknown", [*play, "--playfield", "nope"], SHIPPED)
    add("play-playfield-missing-file", [*play, "--playfield", "gone.yaml"], ["gone.yaml"])
    for kind in PLAYFIELDS:
        c.append(_pf_case("rig", f"play-playfield-{kind}", play, kind))

    # calibrate
    cal = ["calibrate", "--out", "cam.yaml"]
    add("calibrate-images-missing", [*cal, "--images", "nope"], ["nope"])
    add("calibrate-images-a-file", [*cal, "--images", "x.jpg"], ["x.jpg"], {"x.jpg": PNG})
    add("calibrate-images-empty", [*cal, "--images", "photos"], ["photos"], {"photos": DIR})
    add(
        "calibrate-images-text-as-jpg",
        [*cal, "--images", "photos"],
        ["photos"],
        {"photos": DIR, "photos/a.jpg": "not a picture", "photos/b.jpg": "nor this"},
    )
    photos = ["--images", str(PHOTOS)]
    add("calibrate-squares-word", [*cal, *photos, "--squares", "five"], ["--squares", "5x7"])
    add("calibrate-squares-half", [*cal, *photos, "--squares", "5x"], ["--squares", "5x7"])
    add("calibrate-square-0", [*cal, *photos, "--square", "0"], ["--square", "> 0"])
    add(
        "calibrate-marker-bigger-than-square",
        [*cal, *photos, "--marker", "0.05"],
        ["marker", "square"],
    )
    add(
        "calibrate-dictionary-unknown",
        [*cal, *photos, "--dictionary", "DICT_BOGUS"],
        ["DICT_BOGUS", "DICT_6X6_250"],
    )
    add(
        "calibrate-out-a-folder",
        ["calibrate", *photos, "--out", "out"],
        ["--out", "out", "folder"],
        {"out": DIR},
    )
    add(
        "calibrate-out-under-a-file",
        ["calibrate", *photos, "--out", "f/cam.yaml"],
        ["--out", "f/cam.yaml"],
        {"f": "a file"},
    )
    add("calibrate-views-0", [*cal, "--images", "v", "--capture", "--views", "0"], ["--views"])
    add(
        "calibrate-capture-camera-unknown",
        [*cal, "--images", "v", "--capture", "--camera", "bogus"],
        ["bogus"],
    )
    add(
        "calibrate-capture-into-a-full-folder",
        [*cal, "--images", "v", "--capture", "--camera", "sim"],
        ["--images", "already holds images"],
        {"v": DIR, "v/a.png": PNG},
    )
    c.append(
        _pf_case(
            "rig",
            "calibrate-capture-playfield-flipper_5m",
            [*cal, "--images", "v", "--capture", "--camera", "sim"],
            "flipper_5m",
        )
    )

    # background
    bg = ["background", "--render", "64x64", "--frames", "2", "--out", "bg.npz"]
    add("background-skip-negative", [*bg, "--skip", "-1"], ["--skip", ">= 0"])
    add("background-frames-0", ["background", "--frames", "0", "--out", "bg.npz"], ["--frames"])
    add("background-kind-unknown", [*bg, "--kind", "median"], ["--kind", "gmm", "averaging"])
    add("background-k-sigma-0", [*bg, "--k-sigma", "0"], ["--k-sigma", "> 0"])
    add("background-threshold-negative", [*bg, "--threshold", "-1"], ["--threshold", "> 0"])
    add("background-out-a-folder", [*bg[:-1], "out"], ["--out", "out", "folder"], {"out": DIR})
    add(
        "background-out-under-a-file",
        [*bg[:-1], "f/bg.npz"],
        ["--out", "f/bg.npz"],
        {"f": "a file"},
    )
    add(
        "background-render-tiny",
        ["background", "--render", "10x10", "--out", "b.npz"],
        ["--render", "64x64"],
    )
    add(
        "background-render-word",
        ["background", "--render", "big", "--out", "b.npz"],
        ["--render", "512x285"],
    )
    add(
        "background-camera-unknown",
        ["background", "--camera", "bogus", "--out", "b.npz"],
        ["bogus"],
    )
    add(
        "background-camera-file-missing",
        ["background", "--camera", "file:nope", "--out", "b.npz"],
        ["nope"],
    )
    add("background-fps-contradicts", [*bg, "--fps", "5"], ["--fps 5", "50 Hz"])
    add("background-no-pixels", ["background", "--out", "b.npz"], ["--render"])
    for kind in ("flipper_5m", "misspelt_key", "garbled"):
        c.append(_pf_case("rig", f"background-playfield-{kind}", bg, kind))

    # map
    mp = ["map", "--out", "map.yaml"]
    add("map-no-camera-model", mp, ["--camera-model"])
    add("map-camera-model-missing", [*mp, "--camera-model", "cam.yaml"], ["cam.yaml"])
    add(
        "map-camera-model-garbled",
        [*mp, "--camera-model", "cam.yaml"],
        ["cam.yaml"],
        {"cam.yaml": GARBLED_YAML},
    )
    add(
        "map-camera-model-a-picture",
        [*mp, "--camera-model", "cam.yaml"],
        ["cam.yaml"],
        {"cam.yaml": PNG},
    )
    add(
        "map-out-a-folder",
        ["map", "--render", "512x285", "--out", "out"],
        ["--out", "out", "folder"],
        {"out": DIR},
    )
    add("map-render-tiny", [*mp, "--render", "10x10"], ["--render", "64x64"])
    # without fiducials (issue 26); the full catalogue is tests/test_rig_map_points.py
    pts = [*mp, "--points", "p.yaml", "--image-size", "640x360"]
    three = "- {px: [10, 10], xy: [0, 0]}\n- {px: [300, 20], xy: [0.3, 0]}\n"
    three += "- {px: [20, 300], xy: [0, 0.3]}\n"
    add("map-points-three", pts, ["p.yaml", "3 point(s)", ">= 4"], {"p.yaml": three})
    line = "".join(f"- {{px: [{10 + 50 * k}, 20], xy: [{0.05 * k}, 0]}}\n" for k in range(5))
    add("map-points-collinear", pts, ["p.yaml", "one line"], {"p.yaml": line})
    for kind in ("flipper_5m", "misspelt_key", "list"):
        c.append(_pf_case("rig", f"map-playfield-{kind}", [*mp, "--render", "512x285"], kind))

    # collect: the plan, the sweep, the recorder, perception, the loop
    col = ["collect", "--train-shots", "1", "--validation-shots", "0"]
    add("collect-controller-mpc", [*col, "--controller", "mpc"], ["--controller", "sweep"])
    add("collect-target-ignored", [*col, "--target", "D"], ["--target", "--sweep"])
    add("collect-position-ignored", [*col, "--position", "0.01"], ["--position", "--sweep"])
    add("collect-predictor-ignored", [*col, "--predictor", "m.npz"], ["--predictor"])
    add("collect-mode-ignored", [*col, "--mode", "sac"], ["--mode"])
    add("collect-sweep-empty", [*col, "--sweep", "0.03", "0.03"], ["--sweep", "LO < HI"])
    add("collect-sweep-reversed", [*col, "--sweep", "0.07", "0"], ["--sweep", "LO < HI"])
    add("collect-sweep-beyond-the-bat", [*col, "--sweep", "0", "5"], ["--sweep HI 5", "reaches"])
    add("collect-sweep-negative", [*col, "--sweep", "-1", "0.03"], ["--sweep LO -1", "off the bat"])
    add("collect-sweep-words", [*col, "--sweep", "a", "b"], ["--sweep", "'a'"])
    add("collect-sweep-nan", [*col, "--sweep", "nan", "0.03"], ["--sweep", "nan"])
    add("collect-starts-unknown", [*col, "--starts", "bogus"], ["--starts bogus", "ramp_upper"])
    add("collect-starts-repeated", [*col, "--starts", "cradled,cradled"], ["--starts", "distinct"])
    add("collect-starts-empty", [*col, "--starts", ","], ["--starts", "distinct"])
    add(
        "collect-no-shots",
        ["collect", "--train-shots", "0", "--validation-shots", "0"],
        ["--train-shots"],
    )
    add("collect-train-shots-negative", ["collect", "--train-shots", "-5"], ["--train-shots"])
    add(
        "collect-image-every-negative",
        [*col, "--record", "rec", "--image-every", "-1"],
        ["--image-every", ">= 0"],
    )
    add("collect-record-a-file", [*col, "--record", "rec"], ["rec"], {"rec": "a file"})
    add(
        "collect-record-holds-a-recording",
        [*col, "--record", "rec"],
        ["rec"],
        {"rec": DIR, "rec/recording.mcap": b"old"},
    )
    add("collect-fps-0", [*col, "--fps", "0"], ["--fps", "> 0"])
    add("collect-fps-contradicts", [*col, "--fps", "5"], ["--fps 5", "50 Hz"])
    add("collect-render-tiny", [*col, "--render", "10x10"], ["--render", "64x64"])
    add("collect-perception-unknown", [*col, "--perception", "radar"], ["--perception", "tracker"])
    add("collect-tracker-without-pixels", [*col, "--perception", "tracker"], ["--render"])
    add(
        "collect-tracker-without-background",
        [*col, "--perception", "tracker", "--render", "64x64"],
        ["--background"],
    )
    trk = [*col, "--perception", "tracker", "--render", "64x64", "--background", "bg.npz"]
    add("collect-background-missing", trk, ["bg.npz"])
    add("collect-background-garbled", trk, ["bg.npz"], {"bg.npz": b"PK\x03\x04garbage"})
    add("collect-background-text", trk, ["bg.npz"], {"bg.npz": "a text file"})
    add("collect-background-wrong-keys", trk, ["bg.npz"], {"bg.npz": _npz(x=np.zeros(3))})
    add(
        "collect-mapping-garbled",
        [*trk, "--mapping", "m.yaml"],
        ["m.yaml"],
        {"m.yaml": GARBLED_YAML, "bg.npz": _npz(x=np.zeros(3))},
    )
    add("collect-actuator-unknown", [*col, "--actuator", "usb"], ["usb", "sim or simavr"])
    add(
        "collect-actuator-serial-on-sim",
        [*col, "--actuator", "serial:/dev/nonexistent"],
        ["--actuator", "sim"],
    )
    add("collect-camera-unknown", [*col, "--camera", "bogus"], ["bogus"])
    add("collect-camera-file-missing", [*col, "--camera", "file:nope"], ["nope"])
    add("collect-seconds-0", [*col, "--seconds", "0"], ["--seconds", "> 0"])
    add("collect-seed-word", [*col, "--seed", "x"], ["--seed", "'x'"])
    for kind in ("flipper_5m", "misspelt_key", "garbled", "folder"):
        c.append(_pf_case("rig", f"collect-playfield-{kind}", col, kind))
    add("collect-playfield-unknown", [*col, "--playfield", "nope"], SHIPPED)
    for kind, (files, says) in PARAMS_FILES.items():
        add(f"collect-params-{kind}", [*col, "--params", "bad.yaml"], ["--params", *says], files)
    bad = [*col, "--params", "bad.yaml"]
    for id, text, says in (
        ("section-misspelt", params(renames={"collect": "colect"}), ["colect", "'collect'"]),
        (
            "key-misspelt",
            params(renames={"collect.sweep_m": "sweep"}),
            ["collect.sweep", "sweep_m"],
        ),
        ("train-shots-0", params({"collect.train_shots": 0}), ["collect.train_shots"]),
        ("starts-unknown", params({"collect.starts": ["bogus"]}), ["collect.starts", "bogus"]),
        (
            "sweep-reversed",
            params({"collect.sweep_m": [0.07, 0.0]}),
            ["collect.sweep_m", "LO < HI"],
        ),
        ("camera-hz-33", params({"loop.camera_hz": 33}), ["camera_hz", "whole number"]),
        ("camera-hz-0", params({"loop.camera_hz": 0}), ["loop.camera_hz", "greater than 0"]),
        (
            "loop-playfield-unknown",
            params({"loop.playfield": "nope"}),
            ["loop.playfield of --params bad.yaml", *SHIPPED],
        ),
        ("loop-missing", params(drop=["loop"]), ["section 'loop' is missing"]),
        ("hold-10s", params({"loop.hold_s": 10}), ["loop.hold_s", "less than or equal to 2"]),
    ):
        add(f"collect-params-{id}", bad, says, {"bad.yaml": text})

    # control: the controller bundle and its loop
    ctl = ["control", "--shots", "1", "--predictor", "tpe.npz"]
    bundle = {"tpe.npz": _copied(lambda s: s.bundle)}
    add(
        "control-default-bundle-missing",
        ["control", "--shots", "1"],
        ["--predictor datasets/models/mlp.npz", "dvc repro train"],
    )
    add("control-predictor-missing", ctl, ["--predictor tpe.npz", "no such"])
    add("control-predictor-garbage", ctl, ["--predictor tpe.npz"], {"tpe.npz": PNG})
    add(
        "control-predictor-truncated",
        ctl,
        ["--predictor tpe.npz"],
        {"tpe.npz": _truncated(lambda s: s.bundle)},
    )
    add("control-predictor-json", ctl, ["--predictor tpe.npz"], {"tpe.npz": '{"format": 1}'})
    add("control-predictor-pickle", ctl, ["--predictor tpe.npz", "pickle"], {"tpe.npz": _pickle})
    add("control-predictor-a-folder", ctl, ["--predictor tpe.npz", "folder"], {"tpe.npz": DIR})
    add(
        "control-predictor-other-npz",
        ctl,
        ["--predictor tpe.npz"],
        {"tpe.npz": _npz(a=np.zeros(2))},
    )
    add(
        "control-controller-sweep", [*ctl, "--controller", "sweep"], ["--controller", "mpc"], bundle
    )
    add("control-target-unknown", [*ctl, "--target", "Z"], ["--target Z", "'A'"], bundle)
    add(
        "control-starts-unknown", [*ctl, "--starts", "bogus"], ["--starts bogus", "cradled"], bundle
    )
    add("control-shots-0", ["control", "--shots", "0"], ["--shots", "> 0"])
    add("control-mode-unknown", [*ctl, "--mode", "fast"], ["--mode", "asac"])
    add("control-fps-contradicts", [*ctl, "--fps", "118"], ["--fps 118", "50 Hz"], bundle)
    add(
        "control-playfield-other",
        [*ctl, "--playfield", "wide_body"],
        ["--playfield wide_body", "trained on playfield"],
        bundle,
    )
    add("control-actuator-unknown", [*ctl, "--actuator", "usb"], ["usb", "sim or simavr"], bundle)
    add("control-camera-file-missing", [*ctl, "--camera", "file:nope"], ["nope"], bundle)
    add("control-record-a-file", [*ctl, "--record", "rec"], ["rec"], {**bundle, "rec": "file"})
    add(
        "control-image-every-negative",
        [*ctl, "--record", "rec", "--image-every", "-2"],
        ["--image-every", ">= 0"],
        bundle,
    )
    for kind in ("flipper_5m", "misspelt_key", "garbled"):
        content, says = PLAYFIELDS[kind]
        c.append(
            Case(
                f"rig.control-playfield-{kind}",
                "rig",
                (*ctl, "--playfield", "pf.yaml"),
                says,
                {**bundle, "pf.yaml": content},
            )
        )

    # infer: a dry run
    inf = ["infer", "--shots", "1", "--predictor", "tpe.npz"]
    add("infer-predictor-missing", inf, ["--predictor tpe.npz", "no such"])
    add("infer-predictor-garbage", inf, ["--predictor tpe.npz"], {"tpe.npz": PNG})
    add(
        "infer-predictor-truncated",
        inf,
        ["--predictor tpe.npz"],
        {"tpe.npz": _truncated(lambda s: s.bundle, 0.3)},
    )
    add("infer-starts-unknown", [*inf, "--starts", "bogus"], ["--starts bogus", "cradled"], bundle)
    add("infer-target-unknown", [*inf, "--target", "Z"], ["--target Z", "'A'"], bundle)
    add("infer-frames-0", [*inf, "--frames", "0"], ["--frames", "> 0"])
    add("infer-shots-0", ["infer", "--shots", "0"], ["--shots", "> 0"])
    add("infer-camera-file-missing", [*inf, "--camera", "file:nope"], ["nope"], bundle)
    sweep = ["infer", "--shots", "1", "--controller", "sweep"]
    add("infer-position-negative", [*sweep, "--position", "-1"], ["--position -1", "off the bat"])
    add("infer-position-beyond-the-bat", [*sweep, "--position", "10"], ["--position 10", "reaches"])
    add("infer-position-nan", [*sweep, "--position", "nan"], ["--position nan", "off the bat"])
    for kind in ("flipper_5m", "misspelt_key", "empty"):
        c.append(_pf_case("rig", f"infer-sweep-playfield-{kind}", sweep, kind))
    add(
        "infer-sweep-params-garbled",
        [*sweep, "--params", "bad.yaml"],
        ["--params", "bad.yaml"],
        {"bad.yaml": GARBLED_YAML},
    )

    # replay: a recording through the tracker
    rec = {"rec": _copied(lambda s: s.recording)}
    rp = ["replay", "rec", "--perception", "truth_noise", "--out", "t.parquet"]
    add("replay-recording-missing", rp, ["rec"])
    add("replay-recording-a-text-file", rp, ["rec"], {"rec": "not a recording"})
    add("replay-recording-empty-folder", rp, ["rec"], {"rec": DIR})
    add("replay-recording-empty-mcap", rp, ["rec"], {"rec": DIR, "rec/recording.mcap": b""})
    add(
        "replay-recording-garbage-mcap",
        rp,
        ["rec"],
        {"rec": DIR, "rec/recording.mcap": b"\x89MCAP0\r\n" + PNG},
    )
    add(
        "replay-recording-cut-in-half",
        rp,
        ["--accept-partial"],
        {"rec": _cut_recording},
        needs=("recording",),
    )
    add(
        "replay-out-a-folder",
        [*rp[:-1], "out"],
        ["--out", "out", "folder"],
        {**rec, "out": DIR},
        needs=("recording",),
    )
    add(
        "replay-out-under-a-file",
        [*rp[:-1], "f/t.parquet"],
        ["--out", "f/t.parquet"],
        {**rec, "f": "a file"},
        needs=("recording",),
    )
    add("replay-frames-0", [*rp, "--frames", "0"], ["--frames", "> 0"])
    add("replay-fps-0", [*rp, "--fps", "0"], ["--fps", "> 0"])
    add(
        "replay-fps-contradicts",
        [*rp, "--fps", "118"],
        ["--fps 118", "50 Hz"],
        rec,
        needs=("recording",),
    )
    add(
        "replay-perception-unknown",
        ["replay", "rec", "--perception", "x", "--out", "t.parquet"],
        ["--perception", "tracker"],
    )
    add(
        "replay-tracker-on-truth-only-frames",
        ["replay", "rec", "--out", "t.parquet"],
        ["pixels", "--perception truth_noise"],
        rec,
        needs=("recording",),
    )
    add(
        "replay-params-garbled",
        [*rp, "--params", "bad.yaml"],
        ["--params", "bad.yaml"],
        {"bad.yaml": GARBLED_YAML},
    )
    for kind in ("flipper_5m", "misspelt_key"):
        content, says = PLAYFIELDS[kind]
        c.append(
            Case(
                f"rig.replay-playfield-{kind}",
                "rig",
                (*rp, "--playfield", "pf.yaml"),
                says,
                {**rec, "pf.yaml": content},
                ("recording",),
            )
        )

    # track-eval: a user's labelled frames (the full catalogue is tests/test_track_eval.py)
    te = ["track-eval", "--images", "f", "--labels", "f", "--ball-radius", "7"]
    frame = {"f/a.png": _small_png}
    add("track-eval-box-outside", te, ["a.txt", "outside the image"],
        {**frame, "f/a.txt": "0 0.99 0.5 0.1 0.1\n"})  # fmt: skip
    add("track-eval-class", te, ["a.txt", "class 1"], {**frame, "f/a.txt": "1 0.5 0.5 0.1 0.1\n"})
    add("track-eval-undecodable", te, ["a.png", "does not decode"],
        {"f/a.png": PNG, "f/a.txt": ""})  # fmt: skip
    add("track-eval-label-without-image", te, ["b.txt", "no image"],
        {**frame, "f/a.txt": "", "f/b.txt": ""})  # fmt: skip
    add("track-eval-few-empty", te, ["--labels f", "empty label files", "at least 20"],
        {**frame, "f/a.txt": ""})  # fmt: skip
    add("track-eval-no-radius", te[:5], ["--ball-radius"], {**frame, "f/a.txt": ""})

    # status
    add("status-actuator-unknown", ["status", "--actuator", "usb"], ["usb", "serial:PORT"])
    add(
        "status-actuator-serial-missing",
        ["status", "--actuator", "serial:/dev/nonexistent"],
        ["/dev/nonexistent"],
    )
    add("status-actuator-serial-no-port", ["status", "--actuator", "serial:"], ["serial:"])
    add("status-seed-word", ["status", "--seed", "x"], ["--seed", "'x'"])
    add("status-playfield-unknown", ["status", "--playfield", "nope"], SHIPPED)
    for kind in ("flipper_5m", "misspelt_key", "binary"):
        c.append(_pf_case("rig", f"status-playfield-{kind}", ["status"], kind))
    return c


# Each stage, the params section it reads and a misspelling of it ("did you mean").
STAGE_SECTIONS = {
    "simulate": ("simulate", "simulat"),
    "calibrate": ("calibrate", "calibrte"),
    "background": ("background", "backgound"),
    "tracking": ("tracking", "trackng"),
    "collect": ("collect", "colect"),
    "label": ("loop", "lopo"),
    "pca": ("pca", "pcaa"),
    "tune": ("tune", "tunee"),
    "train": ("train", "trian"),
    "evaluate": ("evaluate", "evalute"),
    "rl_features": ("rl", "rll"),
    "rl_image": ("rl", "rlx"),
    "rl_modular": ("rl", "rl_"),
    "rl_peer": ("rl", "RL"),
}


def stage_cases() -> list[Case]:
    """Every stage's bad params and bad inputs."""
    c: list[Case] = []

    def add(stage, id, says, files=None, argv=("--params", "bad.yaml"), needs=()):
        c.append(Case(f"stage.{stage}-{id}", stage, tuple(argv), tuple(says), files or {}, needs))

    def bad_params(stage, id, text, says):
        add(stage, f"params-{id}", says, {"bad.yaml": text})

    def add_to(program, id, says, files, argv):  # a program that is not a stage
        c.append(Case(f"{program}-{id}", program, tuple(argv), tuple(says), files or {}))

    for stage, (section, typo) in STAGE_SECTIONS.items():
        for kind, (files, says) in PARAMS_FILES.items():
            add(stage, f"params-{kind}", says, files)
        bad_params(
            stage,
            "section-misspelt",
            params(renames={section: typo}),
            [typo, f"did you mean '{section}'"],
        )
    add("pca", "root-a-file", ["--root", "here"], {"here": "a file"}, ("--root", "here"))

    rows = {
        "simulate": [
            ("games-0", {"simulate.games_per_playfield": 0}, ["simulate.games_per_playfield"]),
            (
                "playfield-unknown",
                {"simulate.playfields": ["nope"]},
                ["simulate.playfields", "nope"],
            ),
            ("seed-word", {"simulate.seed": "abc"}, ["simulate.seed", "valid integer"]),
            ("dt-half-second", {"sim.dt": 0.5}, ["sim.dt", "less than or equal to 0.001"]),
            ("decision-beyond-physics", {"simulate.decision_hz": 5000}, ["simulate.decision_hz"]),
            (
                "key-misspelt",
                {"simulate.games_per_playfeld": 2},
                ["games_per_playfeld", "games_per_playfield"],
            ),
            ("sim-key-unknown", {"sim.dtt": 0.001}, ["sim.dtt", "did you mean 'dt'"]),
        ],
        "calibrate": [
            ("views-1", {"calibrate.views": 1}, ["calibrate.views", "greater than or equal to 3"]),
            (
                "dictionary-unknown",
                {"calibrate.board.dictionary": "DICT_BOGUS"},
                ["calibrate.board", "DICT_BOGUS", "DICT_6X6_250"],
            ),
            ("source-missing", {"calibrate.source": "no/such/folder"}, ["no/such/folder"]),
            ("marker-bigger", {"calibrate.board.marker_length": 0.05}, ["marker", "square"]),
            (
                "camera-width-0",
                {"calibrate.synthetic_camera.width": 0},
                ["calibrate.synthetic_camera.width", "greater than 0"],
            ),
        ],
        "background": [
            ("frames-0", {"background.frames": 0}, ["background.frames"]),
            ("k-sigma-negative", {"background.k_sigma": -1}, ["background.k_sigma"]),
            ("camera-fps", {"camera.fps": 50}, ["camera.fps", "loop.camera_hz"]),
            ("camera-width-word", {"camera.width": "wide"}, ["camera.width", "valid integer"]),
        ],
        "tracking": [
            ("methods-unknown", {"tracking.methods": ["bogus"]}, ["tracking.methods", "gmm"]),
            ("duration-0", {"tracking.duration_s": 0}, ["tracking.duration_s", "greater than 0"]),
            ("mog2-every-0", {"tracking.mog2.every": 0}, ["tracking.mog2.every"]),
            ("mog2-key-misspelt", {"tracking.mog2.histroy": 5}, ["histroy", "'history'"]),
        ],
        "collect": [
            ("train-shots-0", {"collect.train_shots": 0}, ["collect.train_shots"]),
            ("sweep-reversed", {"collect.sweep_m": [0.07, 0.0]}, ["collect.sweep_m", "LO < HI"]),
            ("sweep-beyond-the-bat", {"collect.sweep_m": [0.0, 5.0]}, ["collect.sweep_m", "5"]),
            ("starts-unknown", {"collect.starts": ["bogus"]}, ["collect.starts", "ramp_upper"]),
            ("source-unknown", {"collect.source": "usb"}, ["collect.source", "'sessions'"]),
            (
                "sessions-missing",
                {"collect.source": "sessions", "collect.sessions": ["sessions/x"]},
                ["sessions/x"],
            ),
            ("camera-hz-33", {"loop.camera_hz": 33}, ["camera_hz", "whole number"]),
            ("processes-0", {"collect.processes": 0}, ["collect.processes"]),
        ],
        "label": [
            ("delta-0", {"loop.judging.delta": 0}, ["loop.judging.delta", "greater than 0"]),
            ("flipper-unknown", {"loop.judging.flipper": "middle"}, ["loop.judging.flipper"]),
            ("kalman-key-misspelt", {"loop.kalman.sigma_aa": 1}, ["sigma_aa", "'sigma_a'"]),
        ],
        "pca": [
            ("components-7", {"pca.components": 7}, ["pca.components", "less than or equal to 4"]),
            ("threshold-2", {"pca.threshold": 2}, ["pca.threshold"]),
            ("standardise-word", {"pca.standardise": "maybe"}, ["pca.standardise", "boolean"]),
        ],
        "tune": [
            ("trials-0", {"tune.trials.mlp": 0}, ["tune.trials.mlp"]),
            ("n-jobs-0", {"tune.n_jobs": 0}, ["tune.n_jobs"]),
            ("trials-model-unknown", {"tune.trials.knn": 3}, ["tune.trials.knn", "'mlp'"]),
        ],
        "train": [
            ("n-train-0", {"train.n_train": 0}, ["train.n_train"]),
            ("epochs-word", {"train.mlp_epochs": "many"}, ["train.mlp_epochs"]),
        ],
        "evaluate": [
            ("target-unknown", {"evaluate.targets": ["Z"]}, ["evaluate.targets", "'A'"]),
            ("model-unknown", {"evaluate.models": ["knn"]}, ["evaluate.models", "polynomial"]),
            ("shots-negative", {"evaluate.shots.models": -1}, ["evaluate.shots.models"]),
            ("oracle-step-huge", {"evaluate.oracle_step_m": 1}, ["evaluate.oracle_step_m"]),
        ],
        "rl_features": [
            ("budget-unknown", {"rl.budget": "huge"}, ["rl.budget", "small"]),
            ("target-unknown", {"rl.target": "Z"}, ["rl.target"]),
            ("playfield-unknown", {"rl.playfield": "nope"}, ["rl.playfield", "nope"]),
            ("decision-hz-0", {"rl.decision_hz": 0}, ["rl.decision_hz"]),
            ("seeds-repeated", {"rl.seeds": [7, 7]}, ["rl.seeds", "distinct"]),
            ("seeds-empty", {"rl.seeds": []}, ["rl.seeds"]),
            ("seed-old-key", {"rl.seed": 7}, ["rl.seed", "seeds"]),
            ("holding-cost-negative", {"rl.holding_cost": -0.1}, ["rl.holding_cost"]),
            ("eval-epsilon-0", {"rl.eval_epsilon": 0}, ["rl.eval_epsilon"]),
            ("workers-0", {"rl.workers": 0}, ["rl.workers"]),
        ],
    }
    for stage, cases in rows.items():
        for id, sets, says in cases:
            bad_params(stage, id, params(sets), says)

    # Inputs the stages read under --root (made by the stage before).
    add("label", "shots-missing", ["datasets/shots/shots.parquet", "collect"], argv=())
    add(
        "label",
        "shots-garbled",
        ["datasets/shots/shots.parquet"],
        argv=(),
        files={"datasets/shots/shots.parquet": PNG, "datasets/shots/tracks.parquet": PNG},
    )
    for stage in ("pca", "tune", "train"):
        add(stage, "labels-missing", [LABELS, "label"], argv=())
        add(stage, "labels-garbled", [LABELS], {LABELS: PNG, BEST: "{}"}, argv=())
        add(stage, "labels-a-folder", [LABELS], {LABELS: DIR, BEST: "{}"}, argv=())
        add(
            stage,
            "labels-truncated",
            [LABELS],
            {LABELS: _truncated(lambda s: s.labels), BEST: "{}"},
            argv=(),
            needs=("labels",),
        )
    labels = {LABELS: _copied(lambda s: s.labels)}
    add("train", "best-missing", [BEST, "tune"], labels, argv=(), needs=("labels",))
    add("train", "best-garbled", [BEST], {**labels, BEST: "{not json"}, argv=(), needs=("labels",))
    add("train", "best-a-list", [BEST], {**labels, BEST: "[1, 2]"}, argv=(), needs=("labels",))
    add(
        "train",
        "n-train-beyond-the-data",
        ["train.n_train", "100000", "10"],
        {**labels, BEST: "{}", "bad.yaml": params({"train.n_train": 100000})},
        needs=("labels",),
    )
    add("evaluate", "bundle-missing", [MLP, "train"], argv=())
    add("evaluate", "bundle-garbage", [MLP], {MLP: PNG}, argv=())
    add(
        "evaluate",
        "train-sizes-beyond-the-data",
        ["evaluate.train_sizes", "100000", "10"],
        {
            **labels,
            BEST: "{}",
            MLP: _copied(lambda s: s.bundle),
            "bad.yaml": params(
                {
                    "evaluate.train_sizes": [5, 100000],
                    "evaluate.shots": {"sac_vs_asac": 0, "models": 0, "oracle": 0, "train_size": 1},
                }
            ),
        },
        needs=("labels", "bundle"),
    )

    # report: reads what the stages wrote under --root
    from stages import calibrate, simulate

    cal, sim, events = (
        str(calibrate.DETAILS_PATH),
        str(simulate.DETAILS_PATH),
        str(simulate.EVENTS_PATH),
    )
    # The thesis-budget campaign (python -m pipeline.rl.campaign run|sweep|status).
    for kind, (files, says) in PARAMS_FILES.items():
        add_to("campaign", f"params-{kind}", says, files, ("run", "--params", "bad.yaml"))
    misspelt = {"bad.yaml": params(renames={"rl": "rll"})}
    add_to("campaign", "section-misspelt", ["rll", "did you mean 'rl'"], misspelt,
           ("status", "--params", "bad.yaml"))  # fmt: skip
    add_to("campaign", "workers-0", ["--workers", ">= 1"], {}, ("run", "--workers", "0"))
    add_to("campaign", "out-a-file", ["--out", "here", "a file"], {"here": "x"},
           ("run", "--out", "here"))  # fmt: skip
    add_to(
        "campaign", "findings-none", ["no results in", "empty"], {}, ("findings", "--out", "empty")
    )
    add_to("campaign", "what-unknown", ["invalid choice", "'go'"], {}, ("go",))
    add("report", "root-missing", ["--root", "nowhere"], argv=("--root", "nowhere"))
    add("report", "root-a-file", ["--root", "here"], {"here": "x"}, argv=("--root", "here"))
    add("report", "details-garbled", [cal], {cal: "{oops"}, argv=())
    add("report", "details-a-list", [cal, "an object"], {cal: "[1]"}, argv=())
    add("report", "events-garbled", [events], {sim: "{}", events: PNG}, argv=())
    add("report", "params-flag", ["--params"], argv=("--params", "params.yaml"))
    return c


CASES = rig_cases() + stage_cases()


def _param(case: Case):
    marks = [pytest.mark.slow] if case.slow else []
    return pytest.param(case, id=case.id, marks=marks)


# -- running a case --------------------------------------------------------------------------


class Shared:
    """Artefacts several cases copy in, made once per module (and per xdist worker) when
    first asked for: a controller bundle, a tiny recording, labelled shots."""

    def __init__(self, root: Path):
        self.root = root
        self._made: dict[str, Path] = {}

    def _get(self, name: str, make: Callable[[Path], None]) -> Path:
        if name not in self._made:
            path = self.root / name
            make(path)
            self._made[name] = path
        return self._made[name]

    @property
    def bundle(self) -> Path:
        return self._get("tpe.npz", _make_bundle)

    @property
    def recording(self) -> Path:
        return self._get("rec", _make_recording)

    @property
    def labels(self) -> Path:
        return self._get("labels.parquet", lambda p: _labels()(p, self))


def _make_bundle(path: Path) -> None:
    """A controller bundle of the project's loop profile (a polynomial fitted on synthetic
    data: the cases only need a valid bundle)."""
    from pipeline.models.bundle import ControllerBundle, playfield_digest
    from pipeline.models.polynomial import PolynomialPredictor
    from pipeline.playfield import load_playfield
    from pipeline.profile import load_profile

    rng = np.random.default_rng(0)
    Z = np.column_stack(
        [rng.uniform(0, 0.08, 50), rng.uniform(-0.05, 0.02, 50), rng.uniform(-0.5, 0.5, (50, 2))]
    )
    Y = np.column_stack([np.zeros(50), 0.2 - Z[:, 0]])
    model = PolynomialPredictor(degree=1).fit(Z, Y)
    pf = load_playfield("default")
    profile = load_profile(PARAMS)
    ControllerBundle("tpe", model, profile, "default", playfield_digest(pf)).save(path)


def _make_recording(path: Path) -> None:
    """One simulated shot recorded by ``rig collect`` (truth-only frames)."""
    argv = [
        "collect",
        "--params",
        str(PARAMS),
        "--starts",
        "ramp_middle",
        "--train-shots",
        "1",
        "--validation-shots",
        "0",
        "--record",
        str(path),
    ]
    rc, _, err = run_inprocess("rig", argv, path.parent)
    assert rc == 0, err


@pytest.fixture(scope="module")
def shared(tmp_path_factory) -> Shared:
    return Shared(tmp_path_factory.mktemp("shared"))


def prepare(case: Case, ws: Path, shared: Shared) -> None:
    """The case's workspace: the project's params.yaml and the case's files."""
    (ws / "params.yaml").write_text(PARAMS.read_text())
    for rel, content in case.files.items():
        path = ws / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if content is DIR:
            path.mkdir(exist_ok=True)
        elif callable(content):
            content(path, shared)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)


def snapshot(ws: Path) -> dict:
    """Every path under ``ws`` with its size and modification time."""
    out = {}
    for p in sorted(ws.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(ws))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return out


# Programs other than the stages (``python -m stages.<name>``), by their module.
MODULES = {"rig": "rig.cli", "campaign": "pipeline.rl.campaign"}


def _module_of(program: str) -> str:
    return MODULES.get(program, f"stages.{program}")


def _main_of(program: str):
    return importlib.import_module(_module_of(program)).main


def run_inprocess(program: str, argv, cwd: Path) -> tuple[int, str, str]:
    """``program``'s main on ``argv`` in ``cwd``, as its console script runs it: returns
    (exit status, stdout, stderr); an exception escaping main is printed as a traceback."""
    out, err = io.StringIO(), io.StringIO()
    old = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = _main_of(program)(list(argv))
            except SystemExit as e:
                rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                if isinstance(e.code, str):
                    print(e.code, file=sys.stderr)
            except BaseException:  # what the interpreter would print, and exit status 1
                traceback.print_exc()
                rc = 1
    finally:
        os.chdir(old)
    return int(rc or 0), out.getvalue(), err.getvalue()


def run_subprocess(
    program: str, argv, cwd: Path, timeout: float = TIMEOUT_S
) -> tuple[int, str, str]:
    """``rig ARGV`` or ``python -m stages.PROGRAM ARGV`` as a child process in ``cwd``."""
    module = _module_of(program)
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "SDL_VIDEODRIVER": "dummy",
        "SDL_AUDIODRIVER": "dummy",
    }
    try:
        proc = subprocess.run(
            [sys.executable, "-m", module, *argv],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as e:  # still running: the input was accepted
        return 0, str(e.stdout or ""), f"still running after {timeout} s"
    return proc.returncode, proc.stdout, proc.stderr


def check(case: Case, ws: Path, shared: Shared, runner) -> None:
    """Run ``case`` in ``ws`` with ``runner`` and assert the table's rules."""
    for name in case.needs:
        getattr(shared, name)  # made before the snapshot: not the case's writing
    prepare(case, ws, shared)
    before = snapshot(ws)
    rc, out, err = runner(case.program, case.argv, ws)
    lines = [line for line in err.splitlines() if line.strip()]
    shown = f"\n--- stderr ---\n{err}\n--- stdout ---\n{out[-2000:]}"
    assert "Traceback" not in err, shown
    assert rc != 0, f"accepted (exit 0){shown}"
    assert 1 <= len(lines) <= 2, f"{len(lines)} lines on stderr{shown}"
    missing = [s for s in case.says if s not in err]
    assert not missing, f"stderr does not say {missing}{shown}"
    assert snapshot(ws) == before, f"the workspace changed{shown}"


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_bad_input_is_refused_cleanly(case, tmp_path, shared):
    check(case, tmp_path, shared, run_subprocess if SUBPROCESS else run_inprocess)


def test_the_table_is_large_and_covers_every_program():
    programs = {c.program for c in CASES}
    commands = {c.argv[0] for c in CASES if c.program == "rig"}
    assert len(CASES) >= 150
    assert len({c.id for c in CASES}) == len(CASES)
    assert commands >= {
        "play",
        "calibrate",
        "background",
        "map",
        "collect",
        "control",
        "infer",
        "replay",
        "status",
    }
    assert programs >= {*STAGE_SECTIONS, "report", "rig"}


def test_the_section_registry_knows_every_section_of_params_yaml():
    """pipeline.params.SECTIONS is what the unknown-section check allows: the project's own
    file must pass it (a new section is registered with the code that reads it)."""
    from pipeline.params import SECTIONS, read_params

    assert set(read_params(PARAMS)) <= set(SECTIONS)


def _first_of_each_program() -> list[Case]:
    seen, out = set(), []
    for c in CASES:
        key = c.argv[0] if c.program == "rig" else c.program
        if key not in seen and not c.needs:
            seen.add(key)
            out.append(c)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in _first_of_each_program()])
def test_the_real_entry_points(case, tmp_path, shared):
    """One case of every command and stage through ``python -m``: what the in-process
    runner stands for."""
    check(case, tmp_path, shared, run_subprocess)


# -- stop signals (issue 20 item 4) -----------------------------------------------------------


def _default_sigint():
    # A shell that starts pytest in the background ignores SIGINT, and children inherit
    # that; Python then installs no KeyboardInterrupt handler. Ctrl-C at a terminal is the
    # default disposition: give the child that.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn_rig(argv, cwd: Path) -> subprocess.Popen:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "SDL_VIDEODRIVER": "dummy",
        "SDL_AUDIODRIVER": "dummy",
    }
    return subprocess.Popen(
        [sys.executable, "-m", "rig.cli", *argv],
        cwd=cwd,
        env=env,
        preexec_fn=_default_sigint,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


SIGNALS = [pytest.param(signal.SIGINT, id="SIGINT"), pytest.param(signal.SIGTERM, id="SIGTERM")]


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
def test_a_stop_signal_mid_collect_says_what_was_saved_in_one_line(sig, tmp_path):
    from pipeline.shots.sessions import read_session_info
    from rig.recorder import read_recording

    rec = tmp_path / "rec"
    proc = _spawn_rig(
        [
            "collect",
            "--params",
            str(PARAMS),
            "--camera",
            "sim",
            "--train-shots",
            "50",
            "--record",
            str(rec),
        ],
        tmp_path,
    )
    first = proc.stdout.readline()  # the first shot is done: mid-session from here on
    assert first.startswith("  shot   0"), proc.stderr.read()
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err
    name = "SIGINT (Ctrl-C)" if sig == signal.SIGINT else "SIGTERM"
    assert lines[0].startswith(f"rig collect: stopped by {name}; "), lines[0]
    # It says what was saved, and that is what the folder holds: a closed recording and
    # every finished shot in the session's tables, marked incomplete.
    recording = read_recording(rec)
    assert recording.summary is not None and not recording.truncated
    assert f"recorded {recording.summary['frames']} frames into {rec} (closed)" in lines[0]
    plan = yaml.safe_load(PARAMS.read_text())["collect"]
    planned = (50 + plan["validation_shots"]) * len(plan["starts"])
    shots = pq.read_table(rec / "shots.parquet").num_rows
    assert shots >= 1 and f"{shots} of {planned} shots in {rec}'s tables" in lines[0]
    assert read_session_info(rec)["complete"] is False


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS)
def test_a_stop_signal_ends_rig_play_with_one_line(sig, tmp_path):
    proc = _spawn_rig(["play", "--headless", "--realtime", "--autoplay", "--seed", "1"], tmp_path)
    time.sleep(3.0)  # imports, pygame, and a second or so of play
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith("rig play: stopped by ") and "nothing was saved" in lines[0]
    assert "s simulated, score" in lines[0]


# -- sessions and bundles checked, not trusted (issue 27, the review's S, R and K rows) --------
# The S cases give the collect and evaluate stages an edited copy of a real recorded session
# (``rig collect --record`` / ``rig control --record`` on the simulator); the K cases give
# ``rig control --predictor`` an edited copy of a real controller bundle. Each is refused in
# one line naming the file, and writes nothing: a stage's earlier outputs stay as they were.

DAY1 = "sessions/day1"
CTL = "sessions/ctl"
ZERO_SHOTS = {"sac_vs_asac": 0, "models": 0, "oracle": 0, "train_size": 0}


def _control_session(shared) -> Path:
    """A 2-shot ``rig control --record`` session at target A with the shared bundle."""

    def make(path: Path) -> None:
        argv = [
            "control",
            "--params",
            str(PARAMS),
            "--shots",
            "2",
            "--starts",
            "ramp_middle",
            "--target",
            "A",
            "--predictor",
            str(shared.bundle),
            "--record",
            str(path),
        ]
        rc, _, err = run_inprocess("rig", argv, path.parent)
        assert rc == 0, err

    return shared._get("ctl", make)


def _session(edit=None, control: bool = False):
    """A files entry: a copy of the shared collect (or control) session, then ``edit(folder)``."""

    def write(path: Path, shared) -> None:
        import shutil

        shutil.copytree(_control_session(shared) if control else shared.recording, path)
        if edit is not None:
            edit(path)

    return write


def _info(**changes):
    """An edit of session.json: keys set (a value None removes the key)."""

    def edit(folder: Path) -> None:
        import json

        info = json.loads((folder / "session.json").read_text())
        for k, v in changes.items():
            if v is None:
                info.pop(k, None)
            else:
                info[k] = v
        (folder / "session.json").write_text(json.dumps(info))

    return edit


def _profile(dotted: str, value=None, rename: str | None = None):
    def edit(folder: Path) -> None:
        import json

        info = json.loads((folder / "session.json").read_text())
        if rename:
            _rename(info["profile"], dotted, rename)
        else:
            _set(info["profile"], dotted, value)
        (folder / "session.json").write_text(json.dumps(info))

    return edit


def _rows(name: str, change, nullable: bool = False):
    """An edit of one of the session's tables: ``change(list of row dicts) -> rows``, written
    with the file's own schema (``nullable``: every column may hold nulls)."""

    def edit(folder: Path) -> None:
        import pyarrow as pa

        t = pq.read_table(folder / name)
        schema = pa.schema([f.with_nullable(True) for f in t.schema]) if nullable else t.schema
        pq.write_table(pa.Table.from_pylist(change(t.to_pylist()), schema=schema), folder / name)

    return edit


def _set_rows(name: str, nullable: bool = False, **values):
    return _rows(name, lambda rows: [{**r, **values} for r in rows], nullable)


def _tables_of(source: str):
    """An edit: the session's tables replaced by those of the session folder ``source``
    beside it (a control session's tables in a collect folder, or the other way)."""

    def edit(folder: Path) -> None:
        import shutil

        for name in ("shots.parquet", "tracks.parquet"):
            shutil.copy(folder.parent / source / name, folder / name)

    return edit


def _collect_params(sessions=(DAY1,), **sets) -> str:
    return params({"collect.source": "sessions", "collect.sessions": list(sessions), **sets})


def _evaluate_params(sessions=(CTL,), **sets) -> str:
    return params({"evaluate.shots": ZERO_SHOTS, "evaluate.sessions": list(sessions), **sets})


STAGE_ARGV = ("--params", "params.yaml", "--root", ".", "--no-progress")
# An earlier run's outputs, which a refused run must leave alone (S31).
EARLIER = {
    "datasets/shots/recordings/0/recording.mcap": b"an earlier recording",
    "datasets/shots/shots.parquet": b"an earlier table",
}


def session_cases() -> list[Case]:
    """The review's S rows: session folders for the collect and evaluate stages."""
    c: list[Case] = []

    def collect(id, says, edit=None, sessions=(DAY1,), extra=None, **sets):
        # ``extra`` first: an edit may copy from it
        files = {
            **(extra or {}),
            "params.yaml": _collect_params(sessions, **sets),
            DAY1: _session(edit),
            **EARLIER,
        }
        c.append(Case(f"S.collect-{id}", "collect", STAGE_ARGV, tuple(says), files))

    def evaluate(id, says, edit=None, control=True, sessions=(CTL,), extra=None, **sets):
        files = {
            **(extra or {}),
            "params.yaml": _evaluate_params(sessions, **sets),
            CTL: _session(edit, control),
        }
        c.append(Case(f"S.evaluate-{id}", "evaluate", STAGE_ARGV, tuple(says), files))

    info = f"{DAY1}/session.json"
    shots = f"{DAY1}/shots.parquet"
    collect("S01-no-profile", [info, "'profile' is missing"], _info(profile=None))
    collect(
        "S02-profile-bad-value",
        [info, "profile.kalman.sigma_a", "greater than 0"],
        _profile("kalman.sigma_a", -1.0),
    )
    collect(
        "S03-profile-unknown-key",
        [info, "profile.kalman.sigma_aa", "unknown key"],
        _profile("kalman.sigma_a", rename="sigma_aa"),
    )
    collect("S04-profile-camera-hz", [DAY1, "camera_hz"], _profile("camera_hz", 100.0))
    collect(
        "S05-complete-a-string", [info, "'complete'", "JSON boolean", "'no'"], _info(complete="no")
    )
    collect("S05b-complete-missing", [info, "'complete'", "None"], _info(complete=None))
    collect("S06-mode-control", [DAY1, "a control session"], _info(mode="control"))
    collect("S07-old-format", [info, "session/1"], _info(format="pinball-lab/session/0"))
    collect("S08-a-list", [info, "session/1"], lambda f: (f / "session.json").write_text("[1]"))
    collect(
        "S09-truncated",
        [info, "damaged"],
        lambda f: (f / "session.json").write_text('{"format": "pinball-lab/se'),
    )
    collect("S09b-binary", [info, "damaged"], lambda f: (f / "session.json").write_bytes(PNG))
    collect("S10-playfield-renamed", [DAY1, "wide_body"], _info(playfield="wide_body"))
    collect("S14-listed-twice", ["collect.sessions", DAY1, "listed twice"], sessions=(DAY1, DAY1))
    collect(
        "S15-two-spellings",
        ["collect.sessions", "sessions/alias", DAY1, "listed twice"],
        sessions=(DAY1, "sessions/alias"),
        extra={"sessions/alias": lambda p, s: p.symlink_to("day1")},
    )
    collect("S15b-dot-spelling", ["listed twice"], sessions=(DAY1, "sessions/./day1"))
    collect(
        "S17-shots-missing",
        [DAY1, "shots.parquet is missing"],
        lambda f: (f / "shots.parquet").unlink(),
    )
    collect(
        "S18-tracks-missing",
        [DAY1, "tracks.parquet is missing"],
        lambda f: (f / "tracks.parquet").unlink(),
    )
    collect(
        "S19-shots-truncated",
        [shots, "unreadable"],
        lambda f: (f / "shots.parquet").write_bytes((f / "shots.parquet").read_bytes()[:99]),
    )
    collect("S20-zero-rows", [DAY1, "holds no shots"], _rows("shots.parquet", lambda r: []))
    collect(
        "S21-shot-ids-repeated",
        [shots, "shot_id [0]", "more than once"],
        _rows("shots.parquet", lambda r: r + r),
    )
    collect(
        "S22-split-unknown",
        [shots, "split 'test'", "'train'"],
        _set_rows("shots.parquet", split="test"),
    )
    collect(
        "S22b-start-unknown",
        [shots, "'bogus'", "collect.starts"],
        _set_rows("shots.parquet", start="bogus"),
    )
    collect(
        "S23-flip-time-nan",
        [shots, "flip_time nan", "flipped"],
        _set_rows("shots.parquet", flip_time=float("nan")),
    )
    collect(
        "S23b-no-flip-with-a-flip-time",
        [shots, "never flipped"],
        _set_rows("shots.parquet", flags="no_flip"),
    )
    collect(
        "S23c-flip-time-inf",
        [shots, "flip_time inf"],
        _set_rows("shots.parquet", flip_time=float("inf")),
    )
    collect(
        "S24-control-tables",
        [shots, "lacks column", "shot_id", "another kind"],
        _tables_of("ctl-src"),
        extra={"sessions/ctl-src": _session(control=True)},
    )
    collect(
        "S24b-tracks-unknown-shot",
        [f"{DAY1}/tracks.parquet", "unknown shot 7"],
        _set_rows("tracks.parquet", shot_id=7),
    )
    collect(
        "S24c-empty-split",
        [shots, "empty values", "split"],
        _set_rows("shots.parquet", nullable=True, split=None),
    )
    collect(
        "S26-sessions-under-source-sim",
        ["collect.sessions", "collect.source", "'sim'"],
        **{"collect.source": "sim"},
    )
    collect("S28-complete-false", [DAY1, "not closed"], _info(complete=False))
    # evaluate (session only: every trial at 0 shots)
    cinfo, cshots = f"{CTL}/session.json", f"{CTL}/shots.parquet"
    evaluate("S29-collect-session", [CTL, "a collect session"], control=False)
    evaluate(
        "S30-other-profile", [CTL, "camera_hz", "params.yaml's loop"], _profile("camera_hz", 100.0)
    )
    evaluate("S-complete-a-string", [cinfo, "'complete'"], _info(complete="yes"))
    evaluate("S-profile-bad-value", [cinfo, "profile.hold_s"], _profile("hold_s", 1e9))
    evaluate("S-listed-twice", ["evaluate.sessions", "listed twice"], sessions=(CTL, CTL))
    evaluate(
        "S-shots-repeated",
        [cshots, "shot [0, 1]", "more than once"],
        _rows("shots.parquet", lambda r: r + r),
    )
    evaluate(
        "S-target-unknown", [cshots, "target 'Z'", "'A'"], _set_rows("shots.parquet", target="Z")
    )
    evaluate(
        "S-fired-without-flip-time",
        [cshots, "flip_time nan", "'fired'"],
        _set_rows("shots.parquet", fired=True, flip_time=float("nan")),
    )
    evaluate(
        "S-collect-tables",
        [cshots, "lacks column", "another kind"],
        _tables_of("day1-src"),
        extra={"sessions/day1-src": _session()},
    )
    return c


def _edited_bundle(meta=None, arrays=None, drop=(), reseal=False, unseal=False):
    """A files entry: the shared controller bundle with its JSON document edited
    (``meta(doc)`` in place), its arrays edited (``arrays(members, doc)``), members dropped,
    and its content digest kept as written (an edit after the fact), recomputed
    (``reseal``: a bundle written so by a faulty tool) or removed (``unseal``: a bundle of
    before digests)."""

    def write(path: Path, shared) -> None:
        import json

        from pipeline import datafile

        with np.load(shared.bundle) as z:
            members = {k: z[k] for k in z.files}
        doc = json.loads(bytes(members[datafile.META_KEY]).decode())
        if meta is not None:
            meta(doc)
        text = json.dumps(doc, sort_keys=True).encode()  # as datafile.save dumps it
        members[datafile.META_KEY] = np.frombuffer(text, dtype=np.uint8)
        if arrays is not None:
            arrays(members, doc)
        for k in drop:
            members.pop(k)
        if reseal:
            digests = {
                k: datafile.member_digest(k, v)
                for k, v in members.items()
                if k != datafile.DIGEST_KEY
            }
            record = {
                "format": datafile.DIGEST_FORMAT,
                "members": digests,
                "digest": datafile.content_digest(digests),
            }
            members[datafile.DIGEST_KEY] = np.frombuffer(
                json.dumps(record).encode(), dtype=np.uint8
            )
        if unseal:
            members.pop(datafile.DIGEST_KEY)
        with open(path, "wb") as f:
            np.savez(f, **members)

    return write


def _coef(doc) -> str:
    """The archive member of the polynomial's coefficients."""
    return doc["predictor"]["state"]["coef_"]["__array__"]


def _weights(change):
    def edit(members, doc):
        members[_coef(doc)] = change(members[_coef(doc)])

    return edit


def _doc_set(dotted: str, value):
    return lambda doc: _set(doc, dotted, value)


def bundle_cases() -> list[Case]:
    """The review's K rows: edited controller bundles for ``rig control --predictor``."""
    c: list[Case] = []
    argv = ("control", "--params", "params.yaml", "--shots", "2", "--predictor", "b.npz")

    def add(id, says, content, command=argv):
        c.append(Case(f"K.{id}", "rig", command, ("--predictor b.npz", *says), {"b.npz": content}))

    changed = ["changed after it was written"]
    add("K01-truncated-last-byte", ["not a readable"], _truncated(lambda s: s.bundle, 0.9999))
    add("K02-truncated-90pct", ["not a readable"], _truncated(lambda s: s.bundle, 0.9))
    add("K03-meta-removed", ["no __meta__"], _edited_bundle(drop=["__meta__"]))
    add("K04-array-removed", [*changed, "'a2'", "removed"], _edited_bundle(drop=["a2"]))
    add(
        "K04b-array-added",
        [*changed, "'a99'", "added"],
        _edited_bundle(arrays=lambda m, d: m.update(a99=np.zeros(3))),
    )
    add(
        "K05-camera-hz-100",
        [*changed, "JSON document"],
        _edited_bundle(_doc_set("profile.camera_hz", 100.0)),
    )
    add("K06-camera-hz-33", changed, _edited_bundle(_doc_set("profile.camera_hz", 33.0)))
    add("K07-playfield-name", changed, _edited_bundle(_doc_set("playfield.name", "wide_body")))
    add("K10-format-older", changed, _edited_bundle(_doc_set("format", "x/controller/0")))
    add(
        "K10b-format-older-resealed",
        ["not a controller bundle of format"],
        _edited_bundle(_doc_set("format", "x/controller/0"), reseal=True),
    )
    add("K11-class-unknown", changed, _edited_bundle(_doc_set("predictor.class", "KNN")))
    add(
        "K11b-class-unknown-resealed",
        ["unknown predictor class 'KNN'"],
        _edited_bundle(_doc_set("predictor.class", "KNN"), reseal=True),
    )
    add(
        "K12-extra-kwarg-resealed",
        ["unexpected keyword"],
        _edited_bundle(_doc_set("predictor.params.bogus", 1), reseal=True),
    )
    add(
        "K13-weights-wrong-shape",
        [*changed, "array"],
        _edited_bundle(arrays=_weights(lambda w: np.concatenate([w, w]))),
    )
    add(
        "K13b-weights-wrong-shape-resealed",
        ["cannot predict"],
        _edited_bundle(arrays=_weights(lambda w: np.concatenate([w, w])), reseal=True),
    )
    add(
        "K14-weights-nan",
        [*changed, "array"],
        _edited_bundle(arrays=_weights(lambda w: np.full_like(w, np.nan))),
    )
    add(
        "K14b-weights-nan-resealed",
        ["not finite", "coef_", "dvc repro train"],
        _edited_bundle(arrays=_weights(lambda w: np.full_like(w, np.nan)), reseal=True),
    )
    add(
        "K14c-weights-inf-resealed",
        ["not finite"],
        _edited_bundle(arrays=_weights(lambda w: np.where(w == w.flat[0], np.inf, w)), reseal=True),
    )
    add(
        "K15-meta-not-utf8",
        ["not a readable"],
        _edited_bundle(
            arrays=lambda m, d: m.update(__meta__=np.frombuffer(b"\xff\xfe", np.uint8)), reseal=True
        ),
    )
    add(
        "K16-bad-tuple-marker-resealed",
        ["damaged", "__tuple__"],
        _edited_bundle(_doc_set("predictor.params.degree", {"__tuple__": 5}), reseal=True),
    )
    add(
        "K17-array-ref-missing-resealed",
        ["damaged", "'a99'"],
        _edited_bundle(_doc_set("predictor.state.coef_", {"__array__": "a99"}), reseal=True),
    )
    add(
        "K18-profile-missing-resealed",
        ["no 'profile'"],
        _edited_bundle(lambda d: d.pop("profile"), reseal=True),
    )

    def k19(doc):
        doc["profile"]["camera_hz"] = 0
        doc["profile"]["hold_s"] = -1
        doc["profile"]["bogus"] = 1

    add(
        "K19-profile-bad-values-resealed",
        ["profile", "key 'camera_hz'", "key 'bogus'"],
        _edited_bundle(k19, reseal=True),
    )
    add("K20-predictor-not-bundle", ["not a controller bundle"], _bare_predictor)
    add(
        "K22-hold-s-huge-resealed",
        ["key 'hold_s'", "less than or equal to 2"],
        _edited_bundle(_doc_set("profile.hold_s", 1e9), reseal=True),
    )
    add(
        "K23-tolerance-nan-resealed",
        ["key 'judging.tolerance_in.A'"],
        _edited_bundle(_doc_set("profile.judging.tolerance_in.A", float("nan")), reseal=True),
    )
    add(
        "K24-infer-mpc-samples-huge",
        changed,
        _edited_bundle(_doc_set("profile.mpc.samples", 100_000_000)),
        ("infer", "--params", "params.yaml", "--predictor", "b.npz"),
    )
    add(
        "K26-no-digest",
        ["without a content digest", "retrain: `dvc repro train`"],
        _edited_bundle(unseal=True),
    )
    add(
        "K27-digest-garbled",
        ["damaged", "__digest__"],
        _edited_bundle(arrays=lambda m, d: m.update(__digest__=np.frombuffer(b"{}", np.uint8))),
    )
    return c


def _bare_predictor(path: Path, shared) -> None:
    from pipeline.models.bundle import load_bundle

    load_bundle(shared.bundle).predictor.save(path)


def record_cases() -> list[Case]:
    """The review's R rows that are this part's: ``--record`` into a session folder."""
    argv = (
        "control",
        "--params",
        "params.yaml",
        "--shots",
        "1",
        "--predictor",
        "b.npz",
        "--record",
        "rec",
    )
    return [
        Case(
            "R.R06-control-record-into-collect-session",
            "rig",
            argv,
            ("rec", "already holds a recording"),
            {"b.npz": _copied(lambda s: s.bundle), "rec": _session()},
        ),
    ]


def _r05(path: Path, shared) -> None:
    _session()(path, shared)
    (path / "recording.mcap").unlink()


MY_CASES = session_cases() + bundle_cases() + record_cases()


@pytest.mark.parametrize("case", [_param(c) for c in MY_CASES])
def test_a_session_or_bundle_that_cannot_be_used_is_refused_cleanly(case, tmp_path, shared):
    check(case, tmp_path, shared, run_subprocess if SUBPROCESS else run_inprocess)


def test_the_session_and_bundle_cases_cover_the_review_rows():
    import re

    rows = {m.group(0) for c in MY_CASES for m in [re.search(r"\b[SKR]\d\d", c.id)] if m}
    assert {"S01", "S02", "S03", "S05", "S14", "S15", "S21", "S22", "S23", "S24", "S26"} <= rows
    assert {"K04", "K05", "K13", "K14", "K16", "K17", "K19", "K22", "K23", "K24"} <= rows
    assert len({c.id for c in MY_CASES}) == len(MY_CASES)


R05 = Case(
    "R.R05-collect-record-into-session-without-mcap",
    "rig",
    ("collect", "--params", "params.yaml", "--starts", "ramp_middle", "--train-shots", "1",
     "--validation-shots", "0", "--record", "rec"),
    ("rec", "already holds a recorded session", "session.json"),
    {"rec": _r05},
)  # fmt: skip


def test_record_into_a_folder_holding_a_sessions_tables_keeps_them(tmp_path, shared):
    """R05: ``rig collect --record`` into a folder that holds an earlier session's
    session.json and tables (its MCAP gone) is refused in one line; the tables stay."""
    prepare(R05, tmp_path, shared)
    kept = {n: (tmp_path / "rec" / n).read_bytes() for n in ("session.json", "shots.parquet",
                                                              "tracks.parquet")}  # fmt: skip
    rc, out, err = run_inprocess(R05.program, R05.argv, tmp_path)
    assert rc != 0 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert all(s in err for s in R05.says), err
    assert {n: (tmp_path / "rec" / n).read_bytes() for n in kept} == kept


def test_record_into_a_folder_holding_a_sessions_tables_writes_nothing(tmp_path, shared):
    check(R05, tmp_path, shared, run_inprocess)


@pytest.mark.parametrize(
    "id", ["S.collect-S22-split-unknown", "S.evaluate-S-target-unknown", "K.K05-camera-hz-100"]
)
@pytest.mark.slow
def test_session_and_bundle_refusals_through_the_real_entry_points(id, tmp_path, shared):
    """``python -m stages.collect|evaluate --params ... --root ...`` and ``rig control
    --predictor ...`` as child processes: what the in-process runs stand for."""
    case = next(c for c in MY_CASES if c.id == id)
    check(case, tmp_path, shared, run_subprocess)


def test_an_unedited_session_copy_is_used(tmp_path, shared):
    """The positive control of the S rows: the same copies, unedited, are read (so each
    refusal above is its edit's)."""
    for program, files in (
        ("collect", {"params.yaml": _collect_params(), DAY1: _session()}),
        ("evaluate", {"params.yaml": _evaluate_params(), CTL: _session(control=True)}),
    ):
        ws = tmp_path / program
        ws.mkdir()
        prepare(Case("ok", program, STAGE_ARGV, (), files), ws, shared)
        rc, out, err = run_inprocess(program, STAGE_ARGV, ws)
        assert rc == 0, err
        assert "Traceback" not in err
    assert (tmp_path / "collect/datasets/shots/shots.parquet").is_file()
    assert (tmp_path / "evaluate/reports/metrics/evaluate.json").is_file()


def test_an_unedited_bundle_copy_drives_the_loop(tmp_path, shared):
    """The positive control of the K rows: the bundle as written runs ``rig control``."""
    import shutil

    shutil.copy(shared.bundle, tmp_path / "b.npz")
    (tmp_path / "params.yaml").write_text(PARAMS.read_text())
    rc, out, err = run_inprocess(
        "rig",
        ["control", "--params", "params.yaml", "--shots", "2", "--predictor", "b.npz"],
        tmp_path,
    )
    assert rc == 0, err
    assert "2 shots" in out
