"""Shot sessions from the command line: what ``rig collect`` (sample collection mode) and
``rig control`` (real-time control mode) share.

Both run the rig's sessions (:mod:`rig.session`): on the simulator (``--camera sim``) each
shot is :func:`rig.session.collect_shot` / :func:`rig.session.control_shot` on a
:class:`rig.session.SimRig`, the very code the collect and evaluate stages run, so the same
seed gives the same shot. On hardware the loop runs under :class:`rig.loop.ThreadedRunner` on
the live camera until every planned shot has fired (balls are fed by the machine or a
person) or Ctrl-C; every exit releases all outputs first, then flushes the recording.

With ``--record DIR`` the session is recorded into DIR: the recorder's MCAP and, rewritten
after every shot, the session's own tables and ``session.json``
(:mod:`pipeline.shots.sessions`), which the collect and evaluate stages read.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from pipeline.shots.sessions import CONTROL_SHOTS, CONTROL_TRACKS, session_info
from rig.commands.common import CommandError, make_recorder
from rig.commands.stream import Prepended
from rig.recorder import RecordingTap, shutdown_guard, size_text
from rig.session import MAPPING_NAME, DetectionWatch, SessionTables, check_session_folder
from rig.stop import note_saved

INCH = 0.0254


def _warn(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _say(tap: RecordingTap | None, text: str, level: str = "INFO") -> None:
    """Print a session line (a warning to stderr), and log it into the recording."""
    if level == "INFO":
        print(text, flush=True)
    else:
        _warn(text)
    if tap is not None:
        tap.log(text.strip(), level)


def open_session(args, mode: str, profile, pf, camera: dict, lockstep: bool, **extra):
    """(recorder, tap, tables) of ``--record`` (all None without it)."""
    info = session_info(mode, profile, pf, camera, command=args.command, **extra)
    record = getattr(args, "record", None)
    if record is not None and not (Path(record) / "recording.mcap").exists():
        # An earlier session's tables without its MCAP: refused before the recorder makes
        # one there (a folder with a recording the recorder itself refuses, saying so).
        check_session_folder(record)
    recorder = make_recorder(
        args,
        {"command": args.command, "mode": mode, "camera": camera.get("kind", ""),
         "rate_hz": profile.camera_hz},
        lockstep=lockstep,
    )  # fmt: skip
    if recorder is None:
        return None, None, None
    from pipeline.shots.schema import SHOTS, TRACKS

    schemas = (SHOTS, TRACKS) if mode == "collect" else (CONTROL_SHOTS, CONTROL_TRACKS)
    recorder.describe(playfield=pf)  # Foxglove's scene: the table, the ball, the bats
    tap = RecordingTap(recorder, name=f"rig {args.command}")
    return recorder, tap, SessionTables(recorder.path, info, *schemas)


def control_track(shot: int, records) -> dict:
    """CONTROL_TRACKS columns of one aimed shot's frame records."""
    return {
        "shot": [shot] * len(records),
        "t": [r.t for r in records],
        "found": [bool(r.found) for r in records],
        "x": [r.x for r in records],
        "y": [r.y for r in records],
    }


def run_sim_session(args, rig, mode: str, tasks, shoot: Callable, line: Callable) -> dict:
    """Every task of ``tasks`` through ``shoot(task, wrap, sink) -> result`` on the
    simulator ``rig``, recorded into ``--record``; prints ``line(task, result)`` per shot
    and warns when the tracker misses the ball. Returns the session's facts."""
    camera = {"kind": "sim", "render": list(args.render) if args.render else None,
              "actuator": rig.actuator}  # fmt: skip
    recorder, tap, tables = open_session(args, mode, rig.profile, rig.pf, camera, lockstep=True)
    if recorder is not None and rig.renderer is not None:
        # The rendering camera's exact mapping, for `rig replay` of this recording, and its
        # calibration and pose in the recording (Foxglove).
        from pipeline.camera.mapping import PlayfieldMapping

        mapping = PlayfieldMapping.from_pose(rig.renderer.model)
        mapping.save(recorder.path / MAPPING_NAME)
        recorder.describe(camera=mapping)
    watch = DetectionWatch(
        rig.profile.perception.min_detection, lambda text: _say(tap, text, "WARNING")
    )
    results = []
    with noting_tables(tables, len(tasks)), shutdown_guard(None, recorder) as interrupt:
        for i, task in enumerate(tasks):
            interrupt.check()
            if tap is not None:
                tap.shot = i
            out = shoot(task, None if tap is None else tap.perception, tap)
            results.append(out)
            if rig.tracker is not None:
                watch.add(out["visible"], out["found"])
            if tables is not None:
                tables.add(*_session_rows(mode, i, task, out))
            _say(tap, line(task, out))
    facts = {"shots": len(results)}
    if rig.tracker is not None and watch.visible:
        facts.update(detection=watch.share, ball_in_view=watch.visible, ball_found=watch.found)
        _say(tap, f"tracker: ball found in {100 * watch.share:.1f}% of {watch.visible} frames "
                  "with a ball in view")  # fmt: skip
        if watch.low:
            _say(tap, watch.message("in this session"), "WARNING")
    if recorder is not None:
        facts["recording"] = recorder.close()
        tables.close(facts)
        size = size_text(facts["recording"], len(results))
        print(f"recorded {len(results)} shots into {args.record} ({size})")
    return {"results": results, **facts}


@contextmanager
def noting_tables(tables: SessionTables | None, planned: int):
    """A stop signal passing through notes what the session's tables keep: every finished
    shot, the session marked incomplete."""
    try:
        yield
    except KeyboardInterrupt as stop:
        if tables is not None:
            note_saved(stop, f"{len(tables.rows)} of {planned} shots in {tables.folder}'s "
                             "tables (session.json says complete: false)")  # fmt: skip
        raise


def _session_rows(mode: str, i: int, task, out) -> tuple[dict, dict]:
    if mode == "collect":
        return out["row"], out["tracks"]
    r = out["row"]
    row = {
        "shot": i, "start": r["start"], "target": r["target"], "model": r["model"],
        "controller": r["controller"], "seed": r["seed"], "fired": r["fired"],
        "flip_time": r["flip_time"], "delay_s": r["delay_s"],
        "decision_latency_us": r["decision_latency_us"],
    }  # fmt: skip
    return row, control_track(i, out["records"])


class Continuous:
    """A stream whose counter and clock never run back: a recording of several simulated
    shots (each a new game from counter 0) replayed as one live camera would deliver it."""

    def __init__(self, camera):
        self.camera = camera
        self._counter_offset = 0
        self._t_offset = 0
        self._last: tuple[int, int] | None = None

    def __getattr__(self, name: str):
        return getattr(self.camera, name)

    def grab(self):
        import dataclasses

        frame = self.camera.grab()
        if frame is None:
            return None
        if self._last is not None and frame.counter + self._counter_offset <= self._last[0]:
            self._counter_offset = self._last[0] + 1 - frame.counter
            self._t_offset = self._last[1] + 1_000_000 - frame.t_ns
        counter, t_ns = frame.counter + self._counter_offset, frame.t_ns + self._t_offset
        self._last = (counter, t_ns)
        return dataclasses.replace(frame, counter=counter, t_ns=t_ns)

    def close(self) -> None:
        self.camera.close()


def run_live_session(args, mode: str, profile, pf, shots: list, controller_for: Callable,
                     row_for: Callable) -> dict:  # fmt: skip
    """The real-time loop on a live camera and actuator until each of ``shots`` (planned
    shots: CollectTasks or (start, target) pairs) has fired: shot i is flipped by
    ``controller_for(i)``; ``row_for(i, shot, records, fire_t, delay)`` gives its session
    rows. Recorded into ``--record``."""
    from rig.commands.common import make_perception, open_source
    from rig.loop import RigLoop, ThreadedRunner

    source, actuator = open_source(args, args.actuator, profile, pace=True)
    camera = {"kind": args.camera, "actuator": args.actuator, "rate_hz": profile.camera_hz}
    recorder, tap, tables = open_session(args, mode, profile, pf, camera, lockstep=False)
    with noting_tables(tables, len(shots)), shutdown_guard(actuator, recorder) as interrupt:
        first = source.camera.grab()
        if first is None:
            raise CommandError(f"camera {args.camera} delivered no frame")
        camera["size"] = [int(first.image.shape[1]), int(first.image.shape[0])]
        if tables is not None:
            tables.info["camera"] = camera
        perception = make_perception(args, first, profile, pf, source.renderer)
        if recorder is not None:
            # The tracker's mapping (--mapping, or the synthetic camera's): the camera's
            # calibration and pose in the recording.
            recorder.describe(camera=getattr(perception, "mapping", None))
        cam = Continuous(Prepended(source.camera, first))
        if tap is not None:
            cam = tap.camera(cam)
        commanded = actuator if tap is None else tap.actuator(actuator)
        state = {"i": 0, "since": 0}
        loop = RigLoop(perception, controller_for(0), commanded, profile, sink=tap)
        if tap is not None:
            tap.shot = 0
        _say(tap, f"shot 0: feed a ball from {_start_of(shots[0])}")

        def stop(rec) -> str | None:
            interrupt.check()
            if not rec.fired:
                return None
            i = state["i"]
            fire_t = rec.fire_time_ns(loop.period_ns, loop.lead_frames) * 1e-9
            # The shot's frames: from the last shot's flip to the end of this one's launch.
            records = loop.records[state["since"] :]
            if tables is not None:
                tables.add(*row_for(i, shots[i], records, fire_t, rec.delay_s))
            _say(tap, f"  shot {i:3d} {_start_of(shots[i]):<12} flip at {fire_t:.4f} s")
            state["i"], state["since"] = i + 1, len(loop.records)
            if state["i"] >= len(shots):
                return "shots"
            loop.controller = controller_for(state["i"])  # one flip per ball
            loop.controller.reset()
            if tap is not None:
                tap.shot = state["i"]
            _say(tap, f"shot {state['i']}: feed a ball from {_start_of(shots[state['i']])}")
            return None

        out = ThreadedRunner(loop, cam).run(stop=stop, duration_s=args.seconds)
    print(
        f"rig {args.command}: {out['frames']} frames, {out['fired']} fired, "
        f"{out['dropped_frames']} dropped, stale {out['stale']} ({out['reason']})"
    )
    facts = {"shots": state["i"], "frames": out["frames"], "fired": out["fired"]}
    if recorder is not None:
        facts["recording"] = recorder.close()
        tables.close(facts)
        size = size_text(facts["recording"], state["i"])
        print(f"recorded {state['i']} shots into {args.record} ({size})")
    return out


def _start_of(shot) -> str:
    return getattr(shot, "start", None) or (shot[0] if isinstance(shot, tuple) else str(shot))


def shot_line(
    index: int,
    start: str,
    fired: bool,
    flip_t: float,
    delay_s: float,
    end: str,
    frames: int,
    error_in: float | None = None,
    hit: bool | None = None,
) -> str:
    """One shot as the commands print it."""
    head = f"  shot {index:3d} {start:<12}"
    if not fired:
        return f"{head} no flip ({end}, {frames} frames)"
    line = f"{head} flip at {flip_t:.4f} s (+{delay_s * 1e3:.3f} ms), {end}"
    if error_in is not None and math.isfinite(error_in):
        line += f", e_d {error_in:+.2f} in, {'hit' if hit else 'miss'}"
    return line
