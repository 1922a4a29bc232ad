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
the folder and what differs. A session is checked, not trusted: a folder listed twice (under
any spelling), a ``complete`` that is not a JSON boolean, a profile that does not validate,
tables of another mode, repeated shot ids, a split or start the stages do not know, a flip
time that contradicts the shot's flags: each is refused in one line naming the file, before
the stage writes anything.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import ValidationError

from pipeline.profile import LoopProfile
from pipeline.shots.schema import NO_FLIP, SHOTS, SPLITS, TRACKS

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
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SessionError(f"{path}: damaged ({e})") from None
    if not isinstance(info, dict) or info.get("format") != FORMAT:
        raise SessionError(f"{path}: not a pinball-lab session description ({FORMAT})")
    return info


def session_profile(folder: Path, info: dict) -> LoopProfile:
    """The loop profile a session's ``session.json`` names; its problems in one line."""
    from pipeline.params import problems

    path = folder / SESSION_NAME
    if "profile" not in info:
        raise SessionError(
            f"{path}: key 'profile' is missing (the loop profile it was recorded under): "
            "record the session again"
        )
    try:
        return LoopProfile.model_validate(info["profile"])
    except ValidationError as e:
        found = "; ".join(
            f"key 'profile.{'.'.join(loc)}': {what}" for loc, what in problems(LoopProfile, e)
        )
        raise SessionError(f"{path}: {found}") from None


def _check(folder: Path, info: dict, mode: str, profile: LoopProfile, first: dict | None,
           against: str = "params.yaml's loop"):  # fmt: skip
    from pipeline.models.bundle import playfield_digest
    from pipeline.playfield import load_playfield

    if info.get("mode") != mode:
        raise SessionError(f"{folder}: a {info.get('mode')} session, not a {mode} session")
    complete = info.get("complete")
    if not isinstance(complete, bool):
        raise SessionError(
            f"{folder / SESSION_NAME}: key 'complete' must be true or false (a JSON boolean), "
            f"got {complete!r}"
        )
    if not complete:
        raise SessionError(
            f"{folder}: the session was not closed (stopped or killed; its finished shots are "
            f'in {SHOTS_NAME}): record it again, or check it and set "complete": true in '
            f"{SESSION_NAME} to use what it holds"
        )
    theirs = session_profile(folder, info)
    if theirs.digest() != profile.digest():
        diff = ", ".join(profile.differences(theirs)[:4])
        raise SessionError(
            f"{folder}: recorded under another loop profile than {against} "
            f"({against} vs the session's: {diff}); sessions of another loop are never mixed"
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
    """Table ``name`` of ``folder`` read as ``schema``; a file with other columns (a control
    session's tables in a collect folder, say) or empty values where the schema allows none
    is refused naming it."""
    path = folder / name
    if not path.is_file():
        raise SessionError(f"{folder}: {name} is missing (the session holds no shots)")
    kind = "control" if schema in (CONTROL_SHOTS, CONTROL_TRACKS) else "collect"
    try:
        have = pq.read_schema(path).names
        missing = [c for c in schema.names if c not in have]
        if missing:
            raise SessionError(
                f"{path}: lacks column(s) {missing} of a {kind} session's {name}: the tables "
                "of another kind of session?"
            )
        table = pq.read_table(path, columns=schema.names)
        empty = [f.name for f in schema if not f.nullable and table[f.name].null_count]
        if empty:
            raise SessionError(f"{path}: column(s) {empty} hold empty values (none allowed)")
        return table.cast(schema)
    except SessionError:
        raise
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError, ValueError) as e:
        raise SessionError(f"{path}: unreadable ({str(e).splitlines()[0]})") from None


def _once(folder: Path, ids, column: str) -> None:
    """Refuse a shots table in which a shot id appears more than once."""
    seen: set = set()
    twice = sorted({i for i in ids if i in seen or seen.add(i)})
    if twice:
        raise SessionError(
            f"{folder / SHOTS_NAME}: {column} {twice[:5]} appear(s) more than once (one row "
            "per shot): a hand-edited table?"
        )


def _nan(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _check_flip(folder: Path, shot, fired: bool, flip_time, what: str) -> None:
    """A fired shot has a finite flip time; one that never fired has none (NaN)."""
    finite = not _nan(flip_time) and math.isfinite(flip_time)
    if fired and not finite:
        raise SessionError(
            f"{folder / SHOTS_NAME}: shot {shot}: flip_time {flip_time} but {what} it flipped "
            "(a flipped shot has a finite flip time): a hand-edited table?"
        )
    if not fired and not _nan(flip_time):
        raise SessionError(
            f"{folder / SHOTS_NAME}: shot {shot}: flip_time {flip_time} but {what} it never "
            "flipped (NaN expected): a hand-edited table?"
        )


def read_sessions(folders, mode: str, profile: LoopProfile, key: str = "sessions",
                  against: str = "params.yaml's loop"):  # fmt: skip
    """(folder, info) of every session in ``folders``, each checked against ``profile``
    (the same loop, playfield and camera throughout; ``against`` says whose profile it is);
    a folder listed twice, under any spelling of its path, is refused (``key`` names the
    setting that lists them)."""
    if not folders:
        raise SessionError("no session folders given")
    out, first, seen = [], None, {}
    for folder in map(Path, folders):
        real = folder.resolve()
        if real in seen:
            raise SessionError(
                f"{key}: {folder} is {seen[real]} again (the same folder listed twice): list "
                "each session once"
            )
        seen[real] = folder
        info = read_session_info(folder)
        _check(folder, info, mode, profile, first, against)
        first = first or info
        out.append((folder, info))
    return out


def read_collect_sessions(folders, profile: LoopProfile, starts=None, key="collect.sessions"):
    """The SHOTS and TRACKS tables of the collection sessions in ``folders`` (shot ids
    renumbered across them, in order) and a facts dict per shot for the stage's metrics;
    every row checked (see the module doc) before anything is returned."""
    shots_all, tracks_all, facts = [], [], []
    next_id = 0
    for folder, _ in read_sessions(folders, "collect", profile, key):
        shots = _table(folder, SHOTS_NAME, SHOTS).to_pylist()
        if not shots:
            raise SessionError(f"{folder}: the session holds no shots")
        _once(folder, [r["shot_id"] for r in shots], "shot_id")
        tracks = _table(folder, TRACKS_NAME, TRACKS).to_pylist()
        ids = {}
        for row in shots:
            if row["split"] not in SPLITS:
                raise SessionError(
                    f"{folder / SHOTS_NAME}: shot {row['shot_id']} has split {row['split']!r}; "
                    f"allowed: {list(SPLITS)}"
                )
            if starts is not None and row["start"] not in starts:
                raise SessionError(
                    f"{folder / SHOTS_NAME}: shot {row['shot_id']} is from start "
                    f"{row['start']!r}, not in collect.starts {list(starts)}"
                )
            fired = row["flags"] != NO_FLIP
            _check_flip(
                folder, row["shot_id"], fired, row["flip_time"], f"flags {row['flags']!r} say"
            )
            ids[row["shot_id"]] = next_id
            shots_all.append({**row, "shot_id": next_id})
            facts.append({"row": shots_all[-1], "end": "recorded", "session": str(folder)})
            next_id += 1
        for t in tracks:
            if t["shot_id"] not in ids:
                raise SessionError(
                    f"{folder / TRACKS_NAME}: frames of unknown shot {t['shot_id']} (not in "
                    f"{SHOTS_NAME})"
                )
            tracks_all.append({**t, "shot_id": ids[t["shot_id"]]})
    try:
        return (
            pa.Table.from_pylist(shots_all, schema=SHOTS),
            pa.Table.from_pylist(tracks_all, schema=TRACKS),
            facts,
        )
    except (pa.ArrowInvalid, ValueError, TypeError) as e:  # checked above; say which sessions
        raise SessionError(f"{key}: the sessions' tables do not combine ({e})") from None


def read_control_sessions(folders, profile: LoopProfile, key: str = "evaluate.sessions",
                          against: str = "params.yaml's loop") -> list[dict]:  # fmt: skip
    """Every aimed shot of the control sessions in ``folders``: its row of
    :data:`CONTROL_SHOTS`, its frames (dicts of :data:`CONTROL_TRACKS`) and its session;
    every row checked (a target of the playfield, one row per shot, flip times that agree
    with ``fired``) before anything is returned."""
    from pipeline.playfield import load_playfield

    targets = sorted(load_playfield(profile.playfield).targets)
    out = []
    for folder, _ in read_sessions(folders, "control", profile, key, against):
        shots = _table(folder, SHOTS_NAME, CONTROL_SHOTS).to_pylist()
        if not shots:
            raise SessionError(f"{folder}: the session holds no shots")
        _once(folder, [r["shot"] for r in shots], "shot")
        frames: dict[int, list] = {}
        for f in _table(folder, TRACKS_NAME, CONTROL_TRACKS).to_pylist():
            frames.setdefault(f["shot"], []).append(f)
        unknown = sorted(set(frames) - {r["shot"] for r in shots})
        if unknown:
            raise SessionError(
                f"{folder / TRACKS_NAME}: frames of unknown shot(s) {unknown[:5]} (not in "
                f"{SHOTS_NAME})"
            )
        for row in shots:
            if row["target"] not in targets:
                raise SessionError(
                    f"{folder / SHOTS_NAME}: shot {row['shot']} aims at target "
                    f"{row['target']!r}; the playfield has {targets}"
                )
            _check_flip(folder, row["shot"], row["fired"], row["flip_time"], "'fired' says")
            out.append({"row": row, "frames": frames.get(row["shot"], []), "session": str(folder)})
    return out
