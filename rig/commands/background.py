"""``rig background``: capture N frames of the empty table and fit the background model
(thesis eq 4.3: a per-pixel K = 2 Gaussian mixture; or the plain averaging model)."""

from __future__ import annotations

import numpy as np

from rig.commands.common import CommandError, open_source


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
            frames.append(frame.image)
        k += 1
    if len(frames) < count:
        raise CommandError(f"the camera ended after {len(frames)} of {count} frames")
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise CommandError(f"frames of different sizes: {sorted(shapes)}")
    return np.stack(frames)


def run(args) -> int:
    """Capture, fit, save; prints what was fitted."""
    from pipeline.vision.background import AveragingBackground, GMMBackground

    source, _ = open_source(args, None)
    try:
        if source.renderer is not None:
            # The simulated table without a ball: lamps blink and GI drifts as in play.
            shots = source.renderer.empty_frames(args.frames * (args.skip + 1), seed=args.seed)
            frames = np.stack([f.image for f in shots[:: args.skip + 1]])
        else:
            frames = capture(source.camera, args.frames, args.skip)
    finally:
        source.camera.close()
    if args.kind == "gmm":
        model = GMMBackground.fit(frames, k_sigma=args.k_sigma)
    else:
        model = AveragingBackground.fit(frames, threshold=args.threshold)
    model.save(args.out)
    n, h, w, _ = frames.shape
    print(f"rig background: {args.kind} model of {n} frames {w}x{h} -> {args.out}")
    return 0
