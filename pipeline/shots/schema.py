"""The declared schemas of the shot tables (thesis 5.1.2), in one place.

``shots.parquet`` has one row per shot, ``tracks.parquet`` one row per tracked frame of a
shot. Every writer goes through :func:`table`, so a column that is missing, misnamed or of
the wrong type fails at the write with its name, not later in a reader.
"""

from __future__ import annotations

import pyarrow as pa

# Start conditions of the rolling-shot scenario (thesis 5.1.1): three ramp drops + cradled.
STARTS = ("ramp_upper", "ramp_middle", "ramp_lower", "cradled")
SPLITS = ("train", "validation")
# Where a track row's position came from: the tracker on camera frames, or simulator truth
# with documented noise (the stand-in until the perception path is selected).
SOURCES = ("tracker", "truth_noise")
# Phases of a tracked shot: approach (before the flip), launch (leaving the flipper until its
# first collision or change of direction), after (everything later).
PHASES = ("approach", "launch", "after")
# Collector flags: a shot not labelled yet (the label stage's input), one that never flipped.
UNLABELLED = "unlabelled"
NO_FLIP = "no_flip"

SHOTS = pa.schema(
    [
        pa.field("shot_id", pa.int64(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("start", pa.string(), nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
        # simulation time of the flip command reaching the coil, s
        pa.field("flip_time", pa.float64(), nullable=False),
        # commanded delay after the frame capture instant, s (thesis Figure 5.6)
        pa.field("flip_delay", pa.float64(), nullable=False),
        # z_F: Kalman state at the flip instant, playfield frame, m and m/s
        pa.field("x_F", pa.float64()),
        pa.field("y_F", pa.float64()),
        pa.field("xdot_F", pa.float64()),
        pa.field("ydot_F", pa.float64()),
        # launch line x = beta1 * y + beta0 (eq 5.5), playfield frame
        pa.field("beta1", pa.float64()),
        pa.field("beta0", pa.float64()),
        pa.field("launch_points", pa.int64(), nullable=False),
        # "" when the shot is usable; otherwise why not (e.g. "too_few_launch_points")
        pa.field("flags", pa.string(), nullable=False),
    ]
)

TRACKS = pa.schema(
    [
        pa.field("shot_id", pa.int64(), nullable=False),
        pa.field("t", pa.float64(), nullable=False),  # frame timestamp, s
        pa.field("u", pa.float64()),  # distorted pixel centre (NaN when truth-only)
        pa.field("v", pa.float64()),
        pa.field("x", pa.float64()),  # playfield frame, m
        pa.field("y", pa.float64()),
        pa.field("phase", pa.string(), nullable=False),
        pa.field("source", pa.string(), nullable=False),
    ]
)


def table(rows: dict | list[dict], schema: pa.Schema) -> pa.Table:
    """A pyarrow table of ``rows`` (column dict or list of row dicts) checked against ``schema``."""
    if isinstance(rows, list):
        names = schema.names
        rows = {n: [r[n] for r in rows] for n in names}
    missing = [n for n in schema.names if n not in rows]
    extra = [n for n in rows if n not in schema.names]
    if missing or extra:
        raise ValueError(f"columns do not match the schema: missing {missing}, unknown {extra}")
    return pa.Table.from_pydict({n: rows[n] for n in schema.names}, schema=schema)
