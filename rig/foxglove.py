"""Foxglove's well-known messages of a rig recording, as JSON payloads of their official
schemas (rig/schemas.py, rig/foxglove_schemas/): what Foxglove's 3D, Image and Log panels
show with no plugin.

Frames: ``playfield`` is the playfield frame of DESIGN.md (origin at the left flipper
pivot, x to the right, y up the playfield, z out of the table towards the camera, metres);
``camera`` is the camera's optical frame (OpenCV's: x right, y down, z along the view), the
frame of the recorded images and of :func:`camera_calibration`. :func:`camera_transform`
places the camera in the playfield (a ``foxglove.FrameTransform`` playfield -> camera).

- :func:`table_scene`: the table, once per recording (``foxglove.SceneUpdate``): the playfield
  surface, walls, gates, slingshots and ramp rails as line lists, bumpers, the drain line,
  the control region, and each target as a labelled block facing its way.
- :func:`frame_scene`: per frame, the ball where the rig measured it, the simulator's ball
  where there is truth, and the two flipper bats at their angles.
- :func:`log_message`: one ``foxglove.Log`` line.

Geometry is rounded to the micrometre (angles to 1e-6): these messages are for looking at;
the exact numbers are in the ``pinball.*`` topics.
"""

from __future__ import annotations

import math

import numpy as np

PLAYFIELD_FRAME = "playfield"
CAMERA_FRAME = "camera"
LEVELS = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}

# Heights above the playfield (m), for the look of it.
WALL_Z = 0.012  # walls and rails drawn at about half their height
RAMP_Z = 0.03  # a ramp's rails run above the playfield
TARGET_HEIGHT = 0.025
BUMPER_HEIGHT = 0.03

_ZERO = {"sec": 0, "nsec": 0}  # a lifetime of zero: shown until replaced
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def stamp(t_ns: int) -> dict:
    """A ``time`` of Foxglove's schemas from Unix nanoseconds."""
    t = int(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def _r(v: float) -> float:
    return round(float(v), 6)


def _vec(x: float, y: float, z: float = 0.0) -> dict:
    return {"x": _r(x), "y": _r(y), "z": _r(z)}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _yaw(angle: float) -> dict:
    """The quaternion of a rotation by ``angle`` (rad) about the playfield's z."""
    return {"x": 0.0, "y": 0.0, "z": _r(math.sin(angle / 2)), "w": _r(math.cos(angle / 2))}


def _pose(x: float, y: float, z: float = 0.0, orientation: dict | None = None) -> dict:
    return {"position": _vec(x, y, z), "orientation": orientation or _IDENTITY}


def quaternion(rot: np.ndarray) -> dict:
    """The unit quaternion (x, y, z, w) of the 3x3 rotation matrix ``rot``."""
    m = np.asarray(rot, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _entity(t_ns: int, entity_id: str, **primitives) -> dict:
    """A ``foxglove.SceneEntity`` in the playfield frame, shown until replaced."""
    entity = {
        "timestamp": stamp(t_ns),
        "frame_id": PLAYFIELD_FRAME,
        "id": entity_id,
        "lifetime": _ZERO,
        "frame_locked": True,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    for key, value in primitives.items():
        if key == "metadata":
            value = [{"key": str(k), "value": str(v)} for k, v in value.items()]
        entity[key] = value
    return entity


def _lines(segments: list[tuple[tuple, tuple]], z: float, color: dict, thickness: float) -> dict:
    """A ``LINE_LIST`` of the playfield segments ((x0, y0), (x1, y1)) at height ``z``."""
    points = [_vec(p[0], p[1], z) for seg in segments for p in seg]
    return {
        "type": 2,  # LINE_LIST: 0-1, 2-3, ...
        "pose": _pose(0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": False,
        "points": points,
        "color": color,
        "colors": [],
        "indices": [],
    }


def _loop(points, z: float, color: dict, thickness: float) -> dict:
    return {
        "type": 1,  # LINE_LOOP
        "pose": _pose(0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": False,
        "points": [_vec(p[0], p[1], z) for p in points],
        "color": color,
        "colors": [],
        "indices": [],
    }


def _polyline(points, closed: bool = False) -> list[tuple[tuple, tuple]]:
    pts = [tuple(p) for p in points]
    segs = list(zip(pts, pts[1:], strict=False))
    if closed and len(pts) > 2:
        segs.append((pts[-1], pts[0]))
    return segs


def _text(x: float, y: float, z: float, text: str, color: dict) -> dict:
    return {
        "pose": _pose(x, y, z),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,  # font_size in screen pixels
        "color": color,
        "text": text,
    }


def _cylinder(x, y, z, size, color, orientation=None, bottom=1.0, top=1.0) -> dict:
    return {
        "pose": _pose(x, y, z, orientation),
        "size": _vec(*size),
        "bottom_scale": bottom,
        "top_scale": _r(top),
        "color": color,
    }


WALL_COLOR = _color(0.85, 0.85, 0.8)
RAMP_COLOR = _color(0.35, 0.6, 1.0)
GATE_COLOR = _color(1.0, 0.85, 0.2)
SLING_COLOR = _color(1.0, 0.45, 0.3)
DRAIN_COLOR = _color(0.9, 0.1, 0.1)
REGION_COLOR = _color(1.0, 1.0, 0.4, 0.8)
BUMPER_COLOR = _color(0.9, 0.3, 0.6, 0.9)
SURFACE_COLOR = _color(0.16, 0.2, 0.3)
TARGET_COLORS = {"stand": _color(1.0, 0.6, 0.1), "ramp_entrance": _color(0.2, 0.85, 0.9)}
BALL_COLOR = _color(1.0, 0.35, 0.1)
TRUTH_COLOR = _color(0.2, 1.0, 0.3, 0.45)
FLIPPER_COLOR = _color(0.95, 0.95, 1.0)


def table_scene(pf, t_ns: int) -> dict:
    """The table of playfield ``pf`` (a pipeline.playfield.Playfield) as a
    ``foxglove.SceneUpdate`` at log time ``t_ns``: one entity for the playfield (surface,
    walls, gates, slingshots, ramp rails, bumpers, drain, control region) and one per
    target (``target/<name>``)."""
    tb = pf.table
    walls = [s for w in pf.walls for s in _polyline(w.points, w.closed)]
    slings = [s for sl in pf.slingshots for s in _polyline(sl.points, closed=True)]
    gates = [tuple(map(tuple, g.points)) for g in pf.gates]
    rails = [s for r in pf.ramps.values() for w in r.walls for s in _polyline(w.points, w.closed)]
    thin = min([w.thickness for w in pf.walls] or [0.008])
    lines = [_lines(walls, WALL_Z, WALL_COLOR, thin)]
    if slings:
        lines.append(_lines(slings, WALL_Z, SLING_COLOR, thin))
    if gates:
        lines.append(_lines(gates, WALL_Z, GATE_COLOR, thin / 2))
    if rails:
        lines.append(_lines(rails, RAMP_Z, RAMP_COLOR, thin))
    lines.append(_lines([((tb.x_min, pf.drain.y), (tb.x_max, pf.drain.y))], 0.001, DRAIN_COLOR,
                        0.002))  # fmt: skip
    lines += [_loop(region, 0.001, REGION_COLOR, 0.002) for region in pf.control_region.values()]
    surface = {
        "pose": _pose((tb.x_min + tb.x_max) / 2, (tb.y_min + tb.y_max) / 2, -0.001),
        "size": _vec(tb.width, tb.length, 0.002),
        "color": SURFACE_COLOR,
    }
    bumpers = [
        _cylinder(b.center[0], b.center[1], BUMPER_HEIGHT / 2,
                  (2 * b.radius, 2 * b.radius, BUMPER_HEIGHT), BUMPER_COLOR)
        for b in pf.bumpers
    ]  # fmt: skip
    entities = [
        _entity(
            t_ns,
            "playfield",
            cubes=[surface],
            cylinders=bumpers,
            lines=lines,
            metadata={"playfield": pf.name, "incline_deg": tb.incline_deg},
        )  # fmt: skip
    ]
    for name, target in pf.targets.items():
        # The block's local y is the face's outward normal: local x runs along the face.
        facing = math.radians(target.facing_deg)
        x, y = target.center
        block = {
            "pose": _pose(x, y, TARGET_HEIGHT / 2, _yaw(facing - math.pi / 2)),
            "size": _vec(target.width, 0.006, TARGET_HEIGHT),
            "color": TARGET_COLORS.get(target.kind, WALL_COLOR),
        }
        meta = {"kind": target.kind, "width_m": target.width, "facing_deg": target.facing_deg}
        if target.returns_to:
            meta["returns_to"] = target.returns_to
        entities.append(
            _entity(
                t_ns,
                f"target/{name}",
                cubes=[block],
                metadata=meta,
                texts=[_text(x, y, TARGET_HEIGHT + 0.02, name, _color(1, 1, 1))],
            )  # fmt: skip
        )
    return {"deletions": [], "entities": entities}


def flipper_angle(flipper, angle: float | None = None, up: bool | None = None) -> float:
    """A bat's angle (rad, CCW from +x): ``angle`` where known (simulator truth), else its
    stop for ``up``, else its rest."""
    if angle is not None and math.isfinite(angle):
        return float(angle)
    return math.radians(flipper.up_deg if up else flipper.rest_deg)


def _bat(flipper, angle: float) -> dict:
    """A flipper bat as a tapered cylinder lying on the playfield: its wide end round the
    pivot (base radius), its narrow end round the tip (tip radius)."""
    r0, r1, length = flipper.base_radius, flipper.tip_radius, flipper.length
    dx, dy = math.cos(angle), math.sin(angle)
    along = (length + r1 - r0) / 2  # pivot to the middle of the bat's extent
    px, py = flipper.pivot
    # Local z (the cylinder's axis, bottom = wide end) onto the bat's direction: a quarter
    # turn about y (z -> x), then the bat's angle about z.
    c, s, h = math.cos(angle / 2), math.sin(angle / 2), math.sqrt(0.5)
    q = {"x": _r(-s * h), "y": _r(c * h), "z": _r(s * h), "w": _r(c * h)}
    return _cylinder(px + along * dx, py + along * dy, r0, (2 * r0, 2 * r0, length + r0 + r1),
                     FLIPPER_COLOR, q, 1.0, r1 / r0)  # fmt: skip


def _ball(xy, radius: float, color: dict) -> dict:
    return {"pose": _pose(xy[0], xy[1], radius), "size": _vec(*(2 * radius,) * 3),
            "color": color}  # fmt: skip


def frame_scene(
    pf,
    t_ns: int,
    ball_xy=None,
    truth_xy=None,
    angles: dict | None = None,
    up: dict | None = None,
) -> dict:
    """One frame as a ``foxglove.SceneUpdate``: entity ``ball`` (where the rig measured it;
    empty when it did not), ``ball/truth`` (the simulator's ball, only with truth) and
    ``flippers`` (both bats, at ``angles`` (rad) where known, else at their stop for ``up``,
    else at rest). Each replaces the last frame's of the same id."""
    radius = pf.ball.radius
    angles, up = angles or {}, up or {}
    measured = [] if ball_xy is None else [_ball(ball_xy, radius, BALL_COLOR)]
    entities = [_entity(t_ns, "ball", spheres=measured)]
    if truth_xy is not None or angles:
        truth = [] if truth_xy is None else [_ball(truth_xy, radius, TRUTH_COLOR)]
        entities.append(_entity(t_ns, "ball/truth", spheres=truth))
    bats = [
        _bat(f, flipper_angle(f, angles.get(side), up.get(side)))
        for side, f in sorted(pf.flippers.items())
    ]
    entities.append(_entity(t_ns, "flippers", cylinders=bats))
    return {"deletions": [], "entities": entities}


def camera_calibration(model, t_ns: int, frame_id: str = CAMERA_FRAME) -> dict:
    """``foxglove.CameraCalibration`` of ``model`` (a pipeline.camera.model.CameraModel):
    K, its distortion (``plumb_bob`` for k1 k2 p1 p2 [k3], ``rational_polynomial`` for the
    8-term model; the thin-prism and tilt terms of 12 and 14 have no Foxglove name and are
    left out), R = I, P = [K | 0]."""
    k = np.asarray(model.camera_matrix, dtype=np.float64).reshape(3, 3)
    d = [float(v) for v in np.asarray(model.distortion_coefficients).ravel()]
    if len(d) <= 5:
        name, d = "plumb_bob", (d + [0.0] * 5)[:5]
    else:
        name, d = "rational_polynomial", d[:8]
    p = np.column_stack([k, np.zeros(3)])
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "width": int(model.image_width),
        "height": int(model.image_height),
        "distortion_model": name,
        "D": d,
        "K": [float(v) for v in k.ravel()],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [float(v) for v in p.ravel()],
    }


def camera_pose(camera) -> tuple[np.ndarray, np.ndarray] | None:
    """(R, t) of the playfield in the camera frame (camera point = R p + t) of ``camera``: a
    PlayfieldMapping (from its homography) or a posed CameraModel (rvec, tvec); None for a
    model without a playfield pose."""
    if hasattr(camera, "camera_pose"):
        return camera.camera_pose()
    if getattr(camera, "rvec", None) is None:
        return None
    import cv2

    rot, _ = cv2.Rodrigues(np.asarray(camera.rvec, dtype=np.float64))
    return rot, np.asarray(camera.tvec, dtype=np.float64).reshape(3)


def camera_transform(rot: np.ndarray, t: np.ndarray, t_ns: int) -> dict:
    """``foxglove.FrameTransform`` playfield -> camera: the camera's pose in the playfield
    frame, for the playfield-in-camera pose (R, t) (camera point = R p + t)."""
    rot = np.asarray(rot, dtype=np.float64)
    centre = -rot.T @ np.asarray(t, dtype=np.float64).reshape(3)
    return {
        "timestamp": stamp(t_ns),
        "parent_frame_id": PLAYFIELD_FRAME,
        "child_frame_id": CAMERA_FRAME,
        "translation": {"x": float(centre[0]), "y": float(centre[1]), "z": float(centre[2])},
        "rotation": quaternion(rot.T),
    }


def log_message(t_ns: int, message: str, level: str = "INFO", name: str = "rig") -> dict:
    """One ``foxglove.Log`` line at log time ``t_ns`` (level: DEBUG, INFO, WARNING, ERROR,
    FATAL)."""
    if level not in LEVELS:
        raise ValueError(f"log level {level!r}: one of {', '.join(LEVELS)}")
    return {
        "timestamp": stamp(t_ns),
        "level": LEVELS[level],
        "message": str(message),
        "name": str(name),
        "file": "",
        "line": 0,
    }
