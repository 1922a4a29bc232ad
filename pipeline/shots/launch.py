"""Launch-phase segmentation of a tracked shot (thesis 5.1.1, Figure 5.2).

The launch phase runs from the moment the ball loses contact with the flipper to its first
collision or change of direction. On a track of frames (positions only, noisy) it is found
as follows; every threshold is a field of :class:`LaunchParams`.

Start: the first frame at or after ``flip_time + swing_s`` (the bat has finished its
stroke: coil ramp-up plus swing) whose ball centre is at least ``clearance`` beyond the
raised bat's outline (the tapered capsule from the playfield's pivot, length and radii at
``up_deg``). While the ball rides the bat it touches that outline; a ball that is clear of
the raised bat has left it.

End: the launch is a straight line at a steady speed (eq 5.5), so it grows frame by frame
while each new frame fits that line: the launch frames so far and the new one all lie within
``max_offset`` of their orthogonal line fit, and it advances along that line at ``min_speed`` or
more. The first frame that fails (a collision bent or stopped the path), or a frame without
a position (the ball was lost), ends the launch before it. A single frame that fails while
the next one fits the line again is measurement noise, not a collision, and is kept. The
first step must head up the playfield (+y: a shot) at ``min_speed`` or more, or there was no
launch (a missed or late flip). A distance test on the fitted line, rather than the angle of
single steps, works the same at any frame rate: at 125 Hz a launch step is ~2 cm long and
1.5 mm of noise turns single steps by several degrees, while the line fit tightens as the
launch grows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.playfield import Flipper

# Reasons a shot has no usable launch (the ``flags`` column of the shot table).
NO_LAUNCH = "no_launch"  # the ball never came clear of the raised bat, moving
TOO_FEW = "too_few_launch_points"


@dataclass(frozen=True)
class LaunchParams:
    """Thresholds of the launch-phase detection (see the module docstring)."""

    swing_s: float = 0.03  # flip command to the bat's end of stroke, s
    clearance: float = 0.004  # ball surface beyond the raised bat's outline, m
    min_speed: float = 0.5  # a launched ball moves faster than this, m/s
    # a frame farther than this from the launch line is past it, m (4 sigma of 1.5 mm noise)
    max_offset: float = 0.006
    min_points: int = 3  # fewer launch frames than this: no trustworthy line

    def __post_init__(self):
        for name in ("swing_s", "clearance", "min_speed", "max_offset"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"LaunchParams.{name} must be >= 0, got {getattr(self, name)}")
        if self.min_points < 2:
            raise ValueError(
                f"LaunchParams.min_points must be >= 2 (a line needs two), got {self.min_points}"
            )


def bat_clearance(flipper: Flipper, x, y, ball_radius: float) -> np.ndarray:
    """Gap (m) between the ball's surface and the outline of ``flipper`` raised to up_deg.

    The bat is the tapered capsule from the pivot (base_radius) to the tip centre at
    ``length`` (tip_radius); negative values overlap it.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    a = math.radians(flipper.up_deg)
    px, py = flipper.pivot
    ux, uy = math.cos(a), math.sin(a)
    along = np.clip(((x - px) * ux + (y - py) * uy) / flipper.length, 0.0, 1.0)
    cx, cy = px + along * flipper.length * ux, py + along * flipper.length * uy
    radius = flipper.base_radius + along * (flipper.tip_radius - flipper.base_radius)
    return np.hypot(x - cx, y - cy) - radius - ball_radius


def launch_segment(
    t, x, y, flip_time: float, flipper: Flipper, ball_radius: float, params: LaunchParams
) -> tuple[int, int] | None:
    """Indices ``[start, stop)`` of the launch frames of one track, or None if none.

    ``t``, ``x``, ``y`` are the track's frames in time order (s, m; NaN where the ball was
    not seen). A returned segment may be shorter than ``params.min_points``: the caller
    flags it (see :func:`pipeline.shots.labels.label_shot`).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if not (t.shape == x.shape == y.shape):
        raise ValueError(f"t, x, y must have the same length: {t.size}, {x.size}, {y.size}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("track timestamps must increase strictly (sort the frames by t)")
    seen = np.isfinite(x) & np.isfinite(y)
    gap = np.full(t.shape, -np.inf)
    gap[seen] = bat_clearance(flipper, x[seen], y[seen], ball_radius)
    ok = (t >= flip_time + params.swing_s - 1e-9) & seen & (gap >= params.clearance)
    for start in np.flatnonzero(ok):
        # The first step out of the start frame: a ball that leaves the bat slowly or down
        # the playfield was not launched (a missed or late flip).
        d0 = _step(t, x, y, start)
        if d0 is None:
            continue
        if d0[1] < params.min_speed or d0[0][1] <= 0.0:
            return None
        stop = start + 2
        while stop < t.size:
            if _fits(t, x, y, start, stop, stop, params):
                stop += 1
            elif stop + 1 < t.size and _fits(t, x, y, start, stop, stop + 1, params):
                stop += 2  # one noisy frame between two that fit: keep both
            else:
                break
        return int(start), int(stop)
    return None


def _fits(t, x, y, start: int, stop: int, k: int, params: LaunchParams) -> bool:
    """Whether frames [start, stop) plus frame k all lie within ``max_offset`` of their
    orthogonal line fit, and frame k moves along it from frame k - 1 at ``min_speed`` or more.

    The fit includes frame k: a line through the first few noisy frames alone points
    several degrees off, and extrapolated it would reject good frames; a collision still
    leaves frame k far off any line through the frames before it.
    """
    if not (math.isfinite(x[k]) and math.isfinite(y[k])):
        return False
    idx = np.r_[start:stop, k]
    px, py = x[idx], y[idx]
    # The principal direction of the frames (orthogonal fit: no slope, so no singular case),
    # the 2 x 2 scatter's major axis in closed form from exactly rounded sums: LAPACK and
    # BLAS sum in a CPU-dependent order, and the segment must be the same on every machine.
    cx, cy = math.fsum(px) / px.size, math.fsum(py) / py.size
    rx, ry = px - cx, py - cy
    sxx, syy, sxy = math.fsum(rx * rx), math.fsum(ry * ry), math.fsum(rx * ry)
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    ux, uy = math.cos(angle), math.sin(angle)
    if ux * (px[-1] - px[0]) + uy * (py[-1] - py[0]) < 0:
        ux, uy = -ux, -uy
    offset = float(np.abs(rx * uy - ry * ux).max())
    if not (math.isfinite(x[k - 1]) and math.isfinite(y[k - 1])):
        return False
    speed = ((px[-1] - x[k - 1]) * ux + (py[-1] - y[k - 1]) * uy) / (t[k] - t[k - 1])
    return offset <= params.max_offset and speed >= params.min_speed


def _step(t, x, y, i: int) -> tuple[np.ndarray, float] | None:
    """Unit direction and speed of the step from frame i to i + 1 (None without positions)."""
    if i + 1 >= t.size:
        return None
    dx, dy = x[i + 1] - x[i], y[i + 1] - y[i]
    if not (math.isfinite(dx) and math.isfinite(dy)):
        return None
    n = math.hypot(dx, dy)
    if n == 0.0:
        return None
    return np.array([dx / n, dy / n]), n / (t[i + 1] - t[i])
