"""The tracker's debug mode (the thesis' GUI mode): annotated frames written as PNGs.

For frame n, ``{n:06d}_frame.png`` is the image with the fixed mask's outline, the dynamic
mask's boxes (orange), the flipper zones (green when up, grey when down), the search
square (blue), the other blobs' contours (red) and the ball's contour and centroid
(yellow); ``{n:06d}_mask.png`` is the search square's black-and-white image after the
masks, as step 10 saw it. Slow (a full-size PNG per frame): for looking, not for timing.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.vision import steps


def write_debug_frame(folder: Path, index: int, image: np.ndarray, tracker, det, others) -> None:
    """Write the annotated frame ``index`` (and its search-region mask) into ``folder``."""
    out = np.ascontiguousarray(image[..., :3]).copy()
    contours, _ = cv2.findContours(
        tracker.geo.fixed_mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    cv2.drawContours(out, contours, -1, (200, 200, 200), 1)
    for (x, y, w, h), _ in tracker.dynamic.entries:
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), (0, 140, 255), 1)
    for shape in tracker.geo.flippers:
        x, y, w, h = shape.region
        colour = (0, 220, 0) if det.flippers_up.get(shape.side) else (128, 128, 128)
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), colour, 2)
        cv2.putText(out, f"{shape.side} {'up' if det.flippers_up.get(shape.side) else 'down'}",
                    (x, max(y - 6, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2)  # fmt: skip
    cv2.drawContours(out, [b.contour for b in others], -1, (0, 0, 255), 2)
    region = det.region
    if region is not None:
        x, y, w, h = region
        cv2.rectangle(out, (x, y), (x + w - 1, y + h - 1), (255, 128, 0), 2)
    if det.found:
        u, v = det.uv
        cv2.drawMarker(out, (round(u), round(v)), (0, 255, 255), cv2.MARKER_CROSS, 20, 2)
        label = f"ball ({u:.1f}, {v:.1f})"
        if det.xy is not None:
            label += f" = ({det.xy[0]:.3f}, {det.xy[1]:.3f}) m"
        cv2.putText(out, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 255, 255), 2)
    else:
        cv2.putText(out, det.reason, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 255), 2)
    cv2.imwrite(str(folder / f"{index:06d}_frame.png"), out)
    if region is not None:
        binary = tracker._binary(image, region)
        fmask = tracker._flipper_mask(det.flippers_up, tracker.reach)
        if fmask is not None:
            steps.apply_mask(binary, fmask, region)
        steps.apply_mask(binary, tracker.dynamic.allowed, region)
        cv2.imwrite(
            str(folder / f"{index:06d}_mask.png"), steps.close_gaps(binary, tracker.p.kernel)
        )
