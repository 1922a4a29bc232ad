"""Recorded rig sessions as the stages read them.

``rig collect --record DIR`` and ``rig control --record DIR`` write, beside the recorder's
MCAP, ``session.json`` (what the session was: its mode, loop profile, playfield and camera)
and the session's own tables, rewritten after every shot (so a stopped session keeps each
finished shot): ``shots.parquet`` and ``tracks.parquet``. For a collection session these are
the collect stage's SHOTS and TRACKS tables (:mod:`pipeline.shots.schema`); for a control
session one row per aimed shot (:data:`CONTROL_SHOTS`) and the frames of each
(:data:`CONTROL_TRACKS`), which the evaluate stage judges as it judges its own shots.

Sessions are only combined when they were made under the same loop profile (camera rate,
filter, perception, ...), on the same playfield and camera: anything else is refused with
the folder and what differs.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.profile import LoopProfile
from pipeline.shots.schema import SHOTS, TRACKS

FORMAT = "pinball-lab/session/1"
SESSION_NAME = "session.json"
SHOTS_NAME = "shots.parquet"
TRACKS_NAME = "tracks.parquet"
MODES = ("collect", "control")

#: A control session's shots: one row per aimed shot.
CONTROL_SHOTS = pa.schema(
    [
        pa.field("shot", pa.int64(), nullable=False),
        pa.field("start", pa.string(), nullable=False),  # the operator's label ("" unknown)
        pa.field("target", pa.string(), nullable=False),
        pa.field("model", pa.string(), nullable=False),  # the controller bundle's name
        pa.field("controller", pa.string(), nullable=False),  # sac | asac
        pa.field("seed", pa.int64(), nullable=False),  # the simulator's; -1 on hardware
        pa.field("fired", pa.bool_(), nullable=False),
        pa.field("flip_time", pa.float64()),  # s on the camera clock (NaN: never fired)
        pa.field("delay_s", pa.float64()),
        pa.field("decision_latency_us", pa.float64()),
    ]
)
#: A control session's frames: every frame of each shot, the ball where it was found.
CONTROL_TRACKS = pa.schema(
    [
        pa.field("shot", pa.int64(), nullable=False),
        pa.field("t", pa.float64(), nullable=False),  # camera time, s
        pa.field("found", pa.bool_(), nullable=False),
        pa.field("x", pa.float64()),  # playfield frame, m (NaN when not found)
        pa.field("y", pa.float64()),
    ]
)


class SessionError(ValueError):
    """A session folder that cannot be used; the message names it and what is wrong."""


def session_info(mode: str, profile: LoopProfile, pf, camera: dict, **extra) -> dict:
    """What a recorded session says about itself (``session.json``)."""
    from pipeline.models.bundle import playfield_digest

    if mode not in MODES:
        raise ValueError(f"mode {mode!r}; allowed: {MODES}")
    return {
        "format": FORMAT,
        "mode": mode,
        "profile": profile.model_dump(mode="json"),
        "profile_digest": profile.digest(),
        "playfield": pf.name,
        "playfield_digest": playfield_digest(pf),
        "camera": camera,
        **extra,
    }


def read_session_info(folder: str | Path) -> dict:
    """``session.json`` of a recorded session folder (a SessionError names what is wrong)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SessionError(f"{folder}: no such session folder")
    path = folder / SESSION_NAME
    if not path.is_file():
        raise SessionError(
            f"{folder}: not a recorded session (no {SESSION_NAME}); record one with "
            "`rig collect --record DIR` or `rig control --record DIR`"
        )
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise SessionError(f"{path}: damaged ({e})") from None
    if not isinstance(info, dict) or info.get("format") != FORMAT:
        raise SessionError(f"{path}: not a pinball-lab session description ({FORMAT})")
    return info


def _check(folder: Path, info: dict, mode: str, profile: LoopProfile, first: dict | None):
    from pipeline.models.bundle import playfield_digest
    from pipeline.playfield import load_playfield

    if info.get("mode") != mode:
        raise SessionError(f"{folder}: a {info.get('mode')} session, not a {mode} session")
    if not info.get("complete"):
        raise SessionError(
            f"{folder}: the session was not closed (stopped or killed; its finished shots are "
            f'in {SHOTS_NAME}): record it again, or check it and set "complete": true in '
            f"{SESSION_NAME} to use what it holds"
        )
    theirs = LoopProfile.model_validate(info["profile"])
    if theirs.digest() != profile.digest():
        diff = ", ".join(profile.differences(theirs)[:4])
        raise SessionError(
            f"{folder}: recorded under another loop profile than params.yaml's loop "
            f"(params vs session: {diff}); sessions of another loop are never mixed"
        )
    pf = load_playfield(profile.playfield)
    if info.get("playfield") != pf.name or info.get("playfield_digest") != playfield_digest(pf):
        raise SessionError(
            f"{folder}: recorded on playfield {info.get('playfield')!r} (digest "
            f"{info.get('playfield_digest')}), not on loop.playfield {pf.name!r} (digest "
            f"{playfield_digest(pf)})"
        )
    if first is not None and info.get("camera") != first.get("camera"):
        raise SessionError(
            f"{folder}: camera {info.get('camera')} differs from the first session's "
            f"{first.get('camera')}: sessions of different cameras are never mixed"
        )


def _table(folder: Path, name: str, schema: pa.Schema) -> pa.Table:
    path = folder / name
    if not path.is_file():
        raise SessionError(f"{folder}: {name} is missing (the session holds no shots)")
    try:
        return pq.read_table(path, schema=schema)
    except (pa.ArrowInvalid, OSError, ValueError) as e:
        raise SessionError(f"{path}: unreadable ({str(e).splitlines()[0]})") from None


def read_sessions(folders, mode: str, profile: LoopProfile) -> list[tuple[Path, dict]]:
    """(folder, info) of every session in ``folders``, each checked against ``profile``
    (the same loop, playfield and camera throughout)."""
    if not folders:
        raise SessionError("no session folders given")
    out, first = [], None
    for folder in map(Path, folders):
        info = read_session_info(folder)
        _check(folder, info, mode, profile, first)
        first = first or info
        out.append((folder, info))
    return out


def read_collect_sessions(folders, profile: LoopProfile, starts=None):
    """The SHOTS and TRACKS tables of the collection sessions in ``folders`` (shot ids
    renumbered across them, in order) and a facts dict per shot for the stage's metrics."""
    shots_all, tracks_all, facts = [], [], []
    next_id = 0
    for folder, _ in read_sessions(folders, "collect", profile):
        shots = _table(folder, SHOTS_NAME, SHOTS).to_pylist()
        if not shots:
            raise SessionError(f"{folder}: the session holds no shots")
        tracks = _table(folder, TRACKS_NAME, TRACKS).to_pylist()
        ids = {}
        for row in shots:
            ids[row["shot_id"]] = next_id
            shots_all.append({**row, "shot_id": next_id})
            facts.append({"row": shots_all[-1], "end": "recorded", "session": str(folder)})
            next_id += 1
        for t in tracks:
            if t["shot_id"] not in ids:
                raise SessionError(
                    f"{folder}: {TRACKS_NAME} has frames of unknown shot {t['shot_id']}"
                )
            tracks_all.append({**t, "shot_id": ids[t["shot_id"]]})
    if starts is not None:
        unknown = sorted({r["start"] for r in shots_all} - set(starts))
        if unknown:
            raise SessionError(
                f"the sessions hold shots from starts {unknown}, not in collect.starts "
                f"{list(starts)}"
            )
    return (
        pa.Table.from_pylist(shots_all, schema=SHOTS),
        pa.Table.from_pylist(tracks_all, schema=TRACKS),
        facts,
    )


def read_control_sessions(folders, profile: LoopProfile) -> list[dict]:
    """Every aimed shot of the control sessions in ``folders``: its row of
    :data:`CONTROL_SHOTS`, its frames (dicts of :data:`CONTROL_TRACKS`) and its session."""
    out = []
    for folder, _ in read_sessions(folders, "control", profile):
        shots = _table(folder, SHOTS_NAME, CONTROL_SHOTS).to_pylist()
        if not shots:
            raise SessionError(f"{folder}: the session holds no shots")
        frames: dict[int, list] = {}
        for f in _table(folder, TRACKS_NAME, CONTROL_TRACKS).to_pylist():
            frames.setdefault(f["shot"], []).append(f)
        for row in shots:
            out.append({"row": row, "frames": frames.get(row["shot"], []), "session": str(folder)})
    return out
