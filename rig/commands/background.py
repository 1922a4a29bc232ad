"""``rig background``: capture N frames of the empty table and fit the background model
(thesis eq 4.3: a per-pixel K = 2 Gaussian mixture; or the plain averaging model), exactly as
the background stage fits it: :func:`pipeline.vision.background.fit_backgrounds` with the
``background:`` settings of ``--params`` and, when the loop profile compensates GI, each
frame's GI gain divided out first (the tracker then corrects every frame alike). The saved
model says which, and the tracker refuses a model fitted the other way."""

from __future__ import annotations

import numpy as np

from rig.commands.common import (
    CommandError,
    check_memory,
    loop_profile,
    make_renderer,
    open_source,
)

# The fit's peak memory per byte of the frames it fits (measured: `/usr/bin/time -v rig
# background --render 512x288 --frames 10` and `--frames 40`, 1.37 MB more per 0.44 MB
# frame), rounded up.
FIT_BYTES_PER_FRAME_BYTE = 4


def capture(camera, count: int, skip: int = 0) -> np.ndarray:
    """``count`` frames (N, H, W, 3) uint8, every ``skip + 1``-th of the stream."""
    frames = []
    k = 0
    while len(frames) < count:
        frame = camera.grab()
        if frame is None:
            break
        if k % (skip + 1) == 0:
            if frame.image.size == 0:
                raise CommandError(
                    "this camera delivers no pixels (the simulator's truth-only camera): "
                    "render it (--render WxH) or capture from a real camera"
                )
            if not frames:  # the first frame gives the size: refuse before keeping more
                check_fit_memory(count, frame.image.nbytes, 1)
            frames.append(frame.image)
        k += 1
    if len(frames) < count:
        raise CommandError(f"the camera ended after {len(frames)} of {count} frames")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise CommandError(f"frames of different sizes: {sorted(shapes)}")
    return np.stack(frames)


def check_fit_memory(frames: int, frame_bytes: int, held: int) -> None:
    """Refuse a fit of ``frames`` frames of ``frame_bytes`` each (``held`` frames kept per
    fitted one: a render keeps the skipped ones too) that this machine cannot hold."""
    need = frames * frame_bytes * (held + FIT_BYTES_PER_FRAME_BYTE)
    check_memory(need, f"fitting {frames} frames", "fewer --frames, a smaller --render or --skip")


def refuse_other_kinds_flag(args) -> None:
    """--k-sigma is the GMM's threshold (eq 4.3), --threshold the averaging model's (eq
    4.2): the flag of the other model would be ignored, so it is refused."""
    if args.kind == "averaging" and args.k_sigma is not None:
        raise CommandError(
            "--k-sigma is the gmm model's (eq 4.3) and does nothing with --kind averaging: "
            "its threshold is --threshold (grey levels)"
        )
    if args.kind == "gmm" and args.threshold is not None:
        raise CommandError(
            "--threshold is the averaging model's (eq 4.2) and does nothing with --kind gmm: "
            "its threshold is --k-sigma (sigmas)"
        )


def run(args) -> int:
    """Capture, fit, save; prints what was fitted."""
    from pipeline.params import load_section
    from pipeline.vision.background import BackgroundParams, fit_backgrounds

    refuse_other_kinds_flag(args)
    if args.render is not None and args.camera == "sim":
        w, h = args.render
        check_fit_memory(args.frames, w * h * 3, args.skip + 1)
    profile = loop_profile(args)
    try:
        bp = load_section(args.params, "background", BackgroundParams)
    except (ValueError, FileNotFoundError) as e:
        raise CommandError(f"--params {args.params}: {e}") from None
    if args.skip < 0:
        raise CommandError(f"--skip must be >= 0 frames, got {args.skip}")
    if args.k_sigma is not None:
        bp = bp.model_copy(update={"k_sigma": args.k_sigma})
    if args.threshold is not None:
        bp = bp.model_copy(update={"averaging_threshold": args.threshold})
    renderer = make_renderer(args, profile)
    source, _ = open_source(args, None, profile, renderer=renderer)
    try:
        if source.renderer is not None:
            # The simulated table without a ball: lamps blink and GI drifts as in play, as
            # the background stage renders it.
            shots = source.renderer.empty_frames(args.frames * (args.skip + 1))
            frames = np.stack([f.image for f in shots[:: args.skip + 1]])
        else:
            frames = capture(source.camera, args.frames, args.skip)
    finally:
        source.camera.close()
    gi = profile.perception.gi_compensation
    gmm, avg = fit_backgrounds(frames, bp, gi)
    model = gmm if args.kind == "gmm" else avg
    model.save(args.out)
    n, h, w, _ = frames.shape
    how = "GI-normalised" if gi else "raw"
    print(f"rig background: {args.kind} model of {n} {how} frames {w}x{h} -> {args.out}")
    return 0
