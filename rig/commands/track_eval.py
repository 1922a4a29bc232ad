"""``rig track-eval``: the ball tracker scored on your own labelled frames of your machine.

``--images DIR --labels DIR``: frames and their YOLO txt labels (CVAT, Label Studio,
Roboflow; an empty label: no ball), or ``--video FILE --labels DIR`` with labels named by
frame number (CVAT's video export), checked by :mod:`pipeline.vision.labels`; scored by
:mod:`pipeline.vision.track_eval` (definitions there) with the loop profile of ``--params``
(its ``loop.perception`` tracker settings and GI compensation, its ``background:`` fitter).
There is no playfield YAML for someone else's machine: the tracker's geometry is the
frame, a ball radius (``--ball-radius``, or the ``--mapping`` of ``rig map`` with the
``--playfield`` it maps), the whole frame or a ``--mask`` polygon, and no flippers.

Every input is checked before anything is fitted or written; the outputs (a per-frame JSON
and a contact sheet PNG of the misses and false detections) are written atomically.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.io import atomic_write, write_json
from rig.commands.common import CommandError, loop_profile

JSON_NAME, SHEET_NAME = "track_eval.json", "track_eval_sheet.png"


def _writable(out: Path) -> None:
    """Refuse an ``--out`` that cannot take files, before any work (nothing is left
    behind: the probe file is removed, no folder is made)."""
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out}: is a file; name a folder for the results")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise CommandError(f"--out {out}: {parent} is a file, so no folder can be made under it")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".track-eval-probe.")
    except OSError as e:
        raise CommandError(f"--out {out}: {parent} is not writable ({e.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def _mask_polygon(args, shape: tuple[int, int], mapping) -> np.ndarray | None:
    """The fixed mask's pixel polygon: ``--mask`` (a YAML/JSON list of [u, v] points, read
    as `rig map --mask-polygon` reads it), else the one `rig map` saved in ``--mapping``,
    else None (the whole frame)."""
    if args.mask is None:
        return None if mapping is None else mapping.mask_polygon
    from pipeline.camera.points import PointsError, load_polygon

    try:
        return load_polygon(args.mask, (shape[1], shape[0]))
    except PointsError as e:
        raise CommandError(f"--mask {e}") from None


def _mapping(args):
    if args.mapping is None:
        return None
    from pipeline.camera.mapping import MappingError, PlayfieldMapping

    try:
        return PlayfieldMapping.load(args.mapping)
    except (OSError, ValueError, MappingError) as e:
        raise CommandError(f"--mapping {args.mapping}: {e}") from None


def _radius(args, lset, mapping) -> float:
    """The ball's radius in px: ``--ball-radius``, or through ``--mapping`` + ``--playfield``."""
    if args.ball_radius is not None:
        return float(args.ball_radius)
    if mapping is None or args.playfield is None:
        seen = lset.label_radius_px()
        hint = f" (your labelled boxes say about {seen:.1f} px)" if seen else ""
        raise CommandError(
            f"--ball-radius PX is needed{hint}, or --mapping (`rig map`) with the --playfield "
            "it maps"
        )
    from pipeline.playfield import load_playfield
    from pipeline.vision.tracker import geometry_from_playfield

    try:
        pf = load_playfield(args.playfield)
    except (FileNotFoundError, ValueError) as e:
        raise CommandError(f"--playfield {args.playfield}: {e}") from None
    return geometry_from_playfield(pf, mapping, lset.shape).ball_radius_px


def _background(args, shape):
    if args.background is None:
        return None
    from pipeline.vision.background import load_background

    try:
        model = load_background(Path(args.background))
    except FileNotFoundError:
        raise CommandError(f"--background {args.background}: no such file") from None
    except (OSError, ValueError) as e:
        raise CommandError(f"--background {e}") from None
    if tuple(model.shape[:2]) != tuple(shape):
        raise CommandError(
            f"--background {args.background} is {model.shape[1]}x{model.shape[0]} but the "
            f"frames are {shape[1]}x{shape[0]}: fit it on frames of this camera"
        )
    return model


def run(args) -> int:
    """Check everything, track and score every frame, write the JSON and the sheet."""
    from pipeline.params import load_section
    from pipeline.vision.background import BackgroundParams
    from pipeline.vision.labels import LabelError, load_labelled_set, load_video_set
    from stages.tracking import TrackingParams

    profile = loop_profile(args)
    try:
        bp = load_section(args.params, "background", BackgroundParams)
        mog2 = load_section(args.params, "tracking", TrackingParams).mog2
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(f"--params {args.params}: {e}") from None
    out = Path(args.out)
    _writable(out)
    if (args.images is None) == (args.video is None):
        raise CommandError("give the frames as --images DIR or as --video FILE (one of them)")
    with tempfile.TemporaryDirectory(prefix="track-eval-frames.") as store:
        try:
            if args.video is not None:
                lset = load_video_set(Path(args.video), Path(args.labels), Path(store))
            else:
                lset = load_labelled_set(Path(args.images), Path(args.labels))
        except LabelError as e:
            raise CommandError(str(e)) from None
        return _score(args, profile, bp, mog2, lset, out)


def _score(args, profile, bp, mog2, lset, out: Path) -> int:
    """Track and score every frame of ``lset``, write the JSON and the sheet, print."""
    from pipeline.vision import track_eval as te
    from pipeline.vision.labels import LabelError
    from pipeline.vision.tracker import geometry_from_mask

    mapping = _mapping(args)
    radius = _radius(args, lset, mapping)
    polygon = _mask_polygon(args, lset.shape, mapping)
    model = _background(args, lset.shape)
    if model is not None and args.method == "mog2":
        raise CommandError("--background is our GMM/averaging model: --method mog2 fits its own")
    settings = profile.perception
    try:
        geometry = geometry_from_mask(lset.shape, radius, polygon)
        results = te.evaluate(
            lset,
            lambda m: te.build_tracker(m, settings, geometry, args.method),
            radius,
            fit=te.fitter(args.method, bp, settings, mog2.history, mog2.var_threshold),
            model=model,
            sequence=args.sequence,
        )
    except LabelError as e:  # too few empty frames to fit on
        raise CommandError(f"--labels {args.labels}: {e}") from None
    except ValueError as e:  # a model fitted against the profile's GI setting, a bad radius
        raise CommandError(f"tracker: {e}") from None
    n_empty = len(lset.empty)
    background = (
        str(args.background)
        if model is not None
        else f"fitted on the {n_empty} empty frames, two held-out folds"
    )
    settings_doc = {
        "method": args.method,
        "sequence": bool(args.sequence),
        "background": background,
        "ball_radius_px": radius,
        "mask": _mask_name(args, polygon),
        "tolerance": "max(half the box's longer side, the ball radius) from the box centre",
        "gi_compensation": settings.gi_compensation,
        "params": str(args.params),
    }
    doc = te.report(results, settings_doc)
    sheet, left_out = te.contact_sheet(results, radius)
    doc["summary"]["sheet_tiles_left_out"] = left_out
    ok, png = cv2.imencode(".png", sheet)
    if not ok:  # pragma: no cover - a uint8 BGR image always encodes
        raise CommandError("the contact sheet did not encode as PNG")
    atomic_write(out / SHEET_NAME, lambda tmp: Path(tmp).write_bytes(png.tobytes()))
    write_json(out / JSON_NAME, doc)
    _print(doc["summary"], lset, args, background, out, left_out)
    return 0


def _mask_name(args, polygon) -> str:
    if polygon is None:
        return "whole frame"
    return str(args.mask) if args.mask else f"the polygon saved in {args.mapping}"


def _print(s: dict, lset, args, background: str, out: Path, left_out: int) -> None:
    how = "a sequence" if args.sequence else "each from a reset tracker"
    h, w = lset.shape
    print(
        f"rig track-eval: {s['frames']} frames {w}x{h} ({s['frames_with_ball']} with a ball, "
        f"{s['frames_without_ball']} without), {args.method}, {how}; background {background}"
    )

    def share(v):
        return "n/a" if v is None else f"{v:.2f}"

    print(
        f"  recall {share(s['recall'])} ({s['tp']}/{s['frames_with_ball']}), precision "
        f"{share(s['precision'])} ({s['tp']}/{s['detections']}); {s['fn']} missed, "
        f"{s['fp']} false detections"
    )
    if s["median_error_px"] is not None:
        print(
            f"  centre error: median {s['median_error_px']:.2f} px, p90 "
            f"{s['p90_error_px']:.2f} px (over the {s['tp']} found)"
        )
    more = f" ({left_out} more not shown)" if left_out else ""
    print(f"  misses and false detections -> {out / SHEET_NAME}{more}")
    print(f"  per frame -> {out / JSON_NAME}")
