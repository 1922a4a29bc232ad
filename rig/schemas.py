"""Message schemas of a rig recording: Foxglove's where one exists, our own JSON schemas else.

Every channel is JSON-encoded with a JSON Schema, so Foxglove opens a recording with no
plugin. Foxglove's well-known messages carry Foxglove's own official schemas (the files of
the npm package @foxglove/schemas in rig/foxglove_schemas/, so Foxglove recognises them):
camera frames as ``foxglove.CompressedImage`` (bytes base64, as JSON encoding requires), the
ball drawn over them as ``foxglove.ImageAnnotations``, the table, the ball and the flipper
bats in the playfield frame as ``foxglove.SceneUpdate`` (its 3D panel), the camera's
intrinsics as ``foxglove.CameraCalibration``, its pose as a ``foxglove.FrameTransform`` from
"playfield" to "camera", and the loop's log lines as ``foxglove.Log`` (rig/foxglove.py builds
them). The rig's own facts (ball, flippers, simulator truth, decisions, actuator commands and
acks) are ``pinball.*`` objects that its plot and raw-message panels read. ``TRACKS`` is the
Parquet table of the per-frame ball track written beside the MCAP file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa

_NUMBER_OR_NULL = {"type": ["number", "null"]}
_BOOL_OR_NULL = {"type": ["boolean", "null"]}


def _object(title: str, description: str, properties: dict) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
    }


FOXGLOVE_SCHEMAS = Path(__file__).resolve().parent / "foxglove_schemas"


def foxglove_schema(name: str) -> dict:
    """Foxglove's official JSON schema of ``name`` (e.g. ``"foxglove.SceneUpdate"``), as the
    npm package @foxglove/schemas ships it (rig/foxglove_schemas/, MIT)."""
    return json.loads((FOXGLOVE_SCHEMAS / f"{name}.json").read_text())


COMPRESSED_IMAGE = foxglove_schema("foxglove.CompressedImage")
IMAGE_ANNOTATIONS = foxglove_schema("foxglove.ImageAnnotations")
SCENE_UPDATE = foxglove_schema("foxglove.SceneUpdate")
CAMERA_CALIBRATION = foxglove_schema("foxglove.CameraCalibration")
FRAME_TRANSFORM = foxglove_schema("foxglove.FrameTransform")
LOG = foxglove_schema("foxglove.Log")

BALL = _object(
    "pinball.Ball",
    "Ball of one camera frame: detection (distorted px), position (playfield m), Kalman state",
    {
        "counter": {"type": "integer"},
        "t_ns": {"type": "integer"},
        "shot": {"type": "integer"},
        "detected": {"type": "boolean"},
        "u": _NUMBER_OR_NULL,
        "v": _NUMBER_OR_NULL,
        "x": _NUMBER_OR_NULL,
        "y": _NUMBER_OR_NULL,
        "state": {
            "description": "[x, xdot, xddot, y, ydot, yddot] (eq 4.10), null while not tracked",
            "type": ["array", "null"],
            "items": {"type": "number"},
        },
    },
)

FLIPPERS = _object(
    "pinball.Flippers",
    "Flipper states of one frame",
    {
        "counter": {"type": "integer"},
        "left_up": _BOOL_OR_NULL,
        "right_up": _BOOL_OR_NULL,
        "left_angle": _NUMBER_OR_NULL,
        "right_angle": _NUMBER_OR_NULL,
    },
)

TRUTH = _object(
    "pinball.Truth",
    "The simulator's exact state at a frame (simulated cameras only)",
    {
        "counter": {"type": "integer"},
        "ball_visible": {"type": "boolean"},
        "ball_xy": {"type": ["array", "null"], "items": {"type": "number"}},
        "ball_uv": {"type": ["array", "null"], "items": {"type": "number"}},
        "ball_velocity": {"type": ["array", "null"], "items": {"type": "number"}},
        "flippers_up": {"type": "object"},
        "flipper_angles": {"type": "object"},
    },
)

DECISION = _object(
    "pinball.Decision",
    "The controller's answer at a frame",
    {
        "counter": {"type": "integer"},
        "fire": {"type": "boolean"},
        "output": {"type": "string"},
        "delay_s": {"type": "number"},
        "hold_s": {"type": "number"},
        "latency_us": {"type": "number"},
        "reason": {"type": "string"},
    },
)

COMMAND = _object(
    "pinball.ActuatorCommand",
    "A command sent to the actuator",
    {
        "kind": {"enum": ["fire", "press", "release", "cancel", "heartbeat", "limits"]},
        "output": {"type": ["string", "null"]},
        "frame": {"type": ["integer", "null"]},
        "delay_s": _NUMBER_OR_NULL,
        "hold_s": _NUMBER_OR_NULL,
        "seq": {"type": ["integer", "null"]},
    },
)

ACK = _object(
    "pinball.ActuatorAck",
    "The actuator's answer to a command",
    {
        "seq": {"type": ["integer", "null"]},
        "ok": {"type": "boolean"},
        "mcu_time": _NUMBER_OR_NULL,
        "frame": {"type": ["integer", "null"]},
        "error": {"type": "string"},
    },
)

LOOP = _object(
    "pinball.LoopFrame",
    "What the rig loop did with a frame: latency split (us), counter gap, stale decision",
    {
        "counter": {"type": "integer"},
        "dropped": {"type": "integer", "description": "frames missing before this one"},
        "capture_us": {"type": "number"},
        "track_us": {"type": "number"},
        "estimate_us": {"type": "number"},
        "decide_us": {"type": "number"},
        "send_us": {"type": "number"},
        "total_us": {"type": "number"},
        "stale": {"type": "string"},
    },
)

RECORDER_STATS = _object(
    "pinball.RecorderStats",
    "What the recorder wrote and what its data buffer had to drop",
    {
        "written": {"type": "object"},
        "dropped": {"type": "object"},
        "images_skipped": {"type": "integer"},
        "chunks": {"type": "integer"},
    },
)

# topic -> schema; a recording registers exactly these channels, in this order (a reader
# that lost the channel table places channel k on the k-th topic: add new ones at the end).
TOPICS: dict[str, dict] = {
    "/camera/image": COMPRESSED_IMAGE,
    "/camera/annotations": IMAGE_ANNOTATIONS,
    "/ball": BALL,
    "/flippers": FLIPPERS,
    "/sim/truth": TRUTH,
    "/control/decision": DECISION,
    "/actuator/command": COMMAND,
    "/actuator/ack": ACK,
    "/rig/loop": LOOP,
    "/rig/stats": RECORDER_STATS,
    # Foxglove's 3D panel: the table once, the ball and bats every frame, in "playfield".
    "/playfield/table": SCENE_UPDATE,
    "/playfield/scene": SCENE_UPDATE,
    "/camera/calibration": CAMERA_CALIBRATION,  # frame "camera", from the camera model
    "/tf": FRAME_TRANSFORM,  # playfield -> camera
    "/log": LOG,  # the loop's and the session's log lines
}


def schema_bytes(schema: dict) -> bytes:
    """The schema as the bytes an MCAP Schema record holds."""
    return json.dumps(schema, separators=(",", ":")).encode()


# One row per recorded camera frame. Measured position (tracker or truth) and the Kalman
# estimate are separate: the labelling stage refits from the measurements.
TRACKS = pa.schema(
    [
        pa.field("counter", pa.int64(), nullable=False),
        pa.field("t_ns", pa.int64(), nullable=False),  # camera clock
        pa.field("shot", pa.int64(), nullable=False),  # -1 between shots
        pa.field("detected", pa.bool_(), nullable=False),
        pa.field("u", pa.float64()),  # distorted pixel centre
        pa.field("v", pa.float64()),
        pa.field("x", pa.float64()),  # measured, playfield frame, m
        pa.field("y", pa.float64()),
        pa.field("kx", pa.float64()),  # Kalman estimate [x, xdot, xddot, y, ydot, yddot]
        pa.field("kxdot", pa.float64()),
        pa.field("kxddot", pa.float64()),
        pa.field("ky", pa.float64()),
        pa.field("kydot", pa.float64()),
        pa.field("kyddot", pa.float64()),
        pa.field("left_up", pa.bool_()),
        pa.field("right_up", pa.bool_()),
    ]
)
