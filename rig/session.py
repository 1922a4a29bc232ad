"""The rig's two shot sessions, the one implementation that the dvc stages and the CLI run.

- **Collection** (thesis 5.1.2): a planned list of shots (:class:`CollectTask`: start,
  split, the flip's distance along the bat) flipped by the sweep controller; each shot
  becomes a row of ``pipeline.shots.schema.SHOTS`` (unlabelled) and its tracked frames rows
  of ``TRACKS``: what the ``label`` stage reads.
- **Control** (thesis 5.5): shots aimed at a target by a controller (the MPC with a trained
  :class:`~pipeline.models.bundle.ControllerBundle`, or the oracle), each judged by its
  measured launch line (:mod:`pipeline.control.evaluation`).

Both run every frame through :class:`rig.loop.RigLoop` with the :class:`LoopProfile`
given, nothing else. The simulator is one backend (:class:`SimRig`: the simulated
camera, truth + noise or the synthetic camera + tracker, and the simulated or emulated
actuator), run in lockstep so a shot is a pure function of its seed; a live camera and
the firmware are the other (:func:`run_live`). The collect and evaluate stages call
:func:`collect_shot` and :func:`control_shot` on a :class:`SimRig`; ``rig collect`` and
``rig control`` call the same functions, so the same seed gives the same shot either way.

A recorded session folder (``rig collect/control --record DIR``) holds, beside the
recorder's MCAP, ``session.json`` (mode, loop profile, playfield, camera) and the
session's tables (``shots.parquet``, ``tracks.parquet``), rewritten after every shot, so
that a session stopped at any point keeps every finished shot: :mod:`pipeline.shots.sessions`
says what they hold and reads them into the stages.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.control.evaluation import judge_shot
from pipeline.control.mpc import MPCController
from pipeline.control.oracle import FixedTimeController, OracleController
from pipeline.control.sweep import SweepController, sweep_positions
from pipeline.io import write_json
from pipeline.playfield import Playfield
from pipeline.profile import LoopProfile, check_frame_rate
from pipeline.shots.scenario import ScenarioParams, ShotEnd, start_shot
from pipeline.shots.schema import NO_FLIP, SPLITS, UNLABELLED
from pipeline.shots.sessions import SESSION_NAME, SHOTS_NAME, TRACKS_NAME
from pipeline.sim.game import PinballGame
from rig.loop import LATENCY_FIELDS, FrameRecord, RigLoop, run_lockstep
from rig.perception import TruthNoisePerception, reseed_renderer
from rig.stop import held_stops

MAPPING_NAME = "mapping.yaml"  # beside a rendered recording: its camera's exact mapping


# --- seeds --------------------------------------------------------------------------------
def shot_seed(seed: int, *names: str | int) -> int:
    """Seed of one shot from a base seed and its names (start, split, index, attempt; or
    trial, target, start, index): crc32 of the strings, since str hashes are salted per
    process, so the seed is the same in every worker and every command."""
    parts = [zlib.crc32(n.encode()) if isinstance(n, str) else int(n) for n in names]
    ss = np.random.SeedSequence([int(seed), *parts])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def stream_seeds(seed: int) -> tuple[int, int, int]:
    """Independent seeds of a shot's game, perception noise and actuator jitter."""
    g, p, a = np.random.SeedSequence(seed).generate_state(3)
    return int(g), int(p), int(a)


# --- the simulator as a rig backend ---------------------------------------------------------
@dataclass
class SimShot:
    """One rolling shot run through the rig loop on the simulator."""

    start: str
    seed: int
    records: list[FrameRecord]
    fire: object | None  # rig.actuators.sim.FireRecord of the flip, None when never fired
    end: str  # why the shot ended (pipeline.shots.scenario.END_REASONS)
    summary: dict  # RigLoop.summary()
    source: str  # perception source (pipeline.shots.schema.SOURCES)
    period_s: float
    events: list  # the game's events during the shot (pipeline.sim.events.Event)
    visible: int = 0  # frames with the ball in view (simulator truth)


class SimRig:
    """The simulator standing in for the machine: a simulated camera at the profile's rate,
    the perception the profile names and an actuator (``sim``: the simulated synchroniser;
    ``simavr``: the real firmware in the emulator).

    With ``perception.kind: tracker`` the frames are rendered by ``renderer`` (a synthetic
    camera) and measured by ``tracker`` (a ``TrackerPerception``), shared by all shots and
    reseeded per shot (:func:`rig.perception.tracker_path`).
    """

    def __init__(
        self,
        playfield: Playfield,
        profile: LoopProfile,
        actuator: str = "sim",
        renderer=None,
        tracker=None,
    ):
        if actuator not in ("sim", "simavr"):
            raise ValueError(
                f"the simulator presses a simulated table: actuator sim or simavr, not {actuator}"
            )
        check_frame_rate(profile, playfield)
        if profile.perception.kind == "tracker" and (renderer is None or tracker is None):
            raise ValueError("perception 'tracker' on the simulator needs a renderer and a tracker")
        self.pf = playfield
        self.profile = profile
        self.actuator = actuator
        self.renderer = renderer if profile.perception.kind == "tracker" else None
        self.tracker = tracker if profile.perception.kind == "tracker" else None

    def perception(self, seed: int, truth: bool = False):
        """(renderer, perception) of a shot of ``seed``; ``truth``: exact positions, no pixels
        (the oracle's forks plan on the world itself)."""
        if truth:
            return None, TruthNoisePerception(0.0, stream_seeds(seed)[1])
        if self.tracker is not None:
            reseed_renderer(self.renderer, seed)
            return self.renderer, self.tracker
        p = self.profile.perception
        return None, TruthNoisePerception(p.sigma_m, stream_seeds(seed)[1])

    def shot(
        self,
        start: str,
        controller,
        seed: int,
        *,
        truth: bool = False,
        after_flip_s: float | None = None,
        wrap: Callable | None = None,
        sink: Callable[[FrameRecord], None] | None = None,
        dry_run: bool = False,
    ) -> SimShot:
        """Run one rolling shot from ``start`` with ``controller`` (None: only track).

        ``truth``: exact perception and no actuator jitter (the oracle's model of the
        world). ``wrap`` wraps the perception (a recorder's tap); ``sink`` takes each frame's
        record. Same arguments and seed, same shot: the game, the noise and the actuator
        jitter draw from ``seed``'s streams.
        """
        from rig.actuators.factory import make_actuator
        from rig.cameras.sim import SimCamera

        prof = self.profile
        sp = ScenarioParams(
            after_flip_s=after_flip_s or prof.after_flip_s, timeout_s=prof.timeout_s
        )
        game_seed, _, act_seed = stream_seeds(seed)
        game = PinballGame(self.pf, seed=game_seed)
        start_shot(game, start, sp)
        jitter = 0.0 if truth else prof.actuator_jitter_s
        act = make_actuator(self.actuator, game, seed=act_seed, jitter_s=jitter)
        renderer, perception = self.perception(seed, truth)
        source = perception.source
        if wrap is not None:
            perception = wrap(perception)
        cam = SimCamera(game, act, prof.camera_hz, renderer=renderer)
        # Lockstep: wall time must not change a simulated result, so a decision's deadline
        # is recorded (latency) but not enforced.
        loop = RigLoop(
            perception, controller, act, prof, enforce_deadline=False, dry_run=dry_run, sink=sink
        )
        loop.new_shot()
        end = ShotEnd(game, sp)
        visible = 0

        def stop(rec: FrameRecord) -> str | None:
            nonlocal visible
            if act.fired and end.flip_t is None:
                end.flipped(act.fired[0].t_s)
            seen = cam.last.truth.ball_visible if cam.last.truth is not None else rec.found
            visible += bool(seen)
            return end.reason(rec.t, seen)

        try:
            why = run_lockstep(loop, cam, stop)
        finally:
            act.close()
        fire = act.fired[0] if act.fired else None
        return SimShot(
            start, seed, loop.records, fire, why, loop.summary(), source, cam.period_s,
            list(game.events), visible,
        )  # fmt: skip


# --- collection ---------------------------------------------------------------------------
@dataclass(frozen=True)
class CollectPlan:
    """Which shots a collection session makes: per start, ``train_shots`` +
    ``validation_shots``, their flips swept evenly over ``sweep_m`` along the bat."""

    seed: int
    starts: tuple[str, ...]
    train_shots: int
    validation_shots: int
    sweep_m: tuple[float, float]
    max_attempts: int = 3


@dataclass(frozen=True)
class CollectTask:
    """One shot to collect."""

    shot_id: int
    split: str
    start: str
    index: int  # within its start and split
    target_m: float  # distance along the bat at which the flip is aimed
    seed: int  # the plan's base seed
    max_attempts: int = 3  # a shot that never fired is run again from a new seed


def collect_tasks(plan: CollectPlan) -> list[CollectTask]:
    """Every shot of ``plan``, start by start, train before validation; the flip positions
    of each (start, split) sweep ``plan.sweep_m`` in random order (one per stratum)."""
    tasks = []
    for start in plan.starts:
        for split, n in zip(SPLITS, (plan.train_shots, plan.validation_shots), strict=True):
            if n == 0:
                continue
            rng = np.random.default_rng(
                [plan.seed, zlib.crc32(start.encode()), zlib.crc32(split.encode())]
            )
            for i, target in enumerate(sweep_positions(n, *plan.sweep_m, rng)):
                tasks.append(
                    CollectTask(
                        len(tasks), split, start, i, float(target), plan.seed, plan.max_attempts
                    )
                )
    return tasks


def shot_row(task: CollectTask, seed: int, flip_t: float, delay_s: float) -> dict:
    """The SHOTS row of a collected shot (z_F and the labels are the label stage's)."""
    fired = math.isfinite(flip_t)
    return {
        "shot_id": task.shot_id,
        "split": task.split,
        "start": task.start,
        "seed": seed,
        "flip_time": flip_t,
        "flip_delay": delay_s,
        **dict.fromkeys(("x_F", "y_F", "xdot_F", "ydot_F", "beta1", "beta0"), math.nan),
        "launch_points": 0,
        "flags": UNLABELLED if fired else NO_FLIP,
    }


def track_rows(shot_id: int, records, flip_t: float, source: str) -> dict:
    """TRACKS columns of a shot's frames with the ball found (phase by the flip time)."""
    found = [r for r in records if r.found]
    return {
        "shot_id": [shot_id] * len(found),
        "t": [r.t for r in found],
        "u": [r.u for r in found],
        "v": [r.v for r in found],
        "x": [r.x for r in found],
        "y": [r.y for r in found],
        "phase": ["approach" if not (r.t >= flip_t) else "after" for r in found],
        "source": [source] * len(found),
    }


def _collect_line(task: CollectTask, attempt: int, shot: SimShot) -> str:
    """The log line of a collected shot's attempt (in its recording)."""
    head = f"shot {task.shot_id} ({task.split}, {task.start}, attempt {attempt})"
    if shot.fire is None:
        return f"{head}: never fired ({shot.end})"
    return (
        f"{head}: flip at {shot.fire.t_s:.4f} s (+{shot.fire.delay_s * 1e3:.3f} ms), aimed "
        f"{task.target_m * 100:.1f} cm along the bat, {shot.end}"
    )


def collect_shot(rig: SimRig, task: CollectTask, recorder_for=None) -> dict:
    """Run one collection shot on ``rig`` (retrying one that never fired, with a new seed);
    returns its SHOTS row, TRACKS columns and facts. ``recorder_for(task, seed, attempt)``
    gives a (recorder, tap) to record an attempt into, or None."""
    prof = rig.profile
    for attempt in range(task.max_attempts):
        seed = shot_seed(task.seed, task.start, task.split, task.index, attempt)
        ctl = SweepController(
            rig.pf, task.target_m, hold_s=prof.hold_s, lead_frames=prof.lead_frames
        )
        rec = recorder_for(task, seed, attempt) if recorder_for is not None else None
        try:
            shot = rig.shot(
                task.start, ctl, seed, wrap=None if rec is None else rec[1].perception,
                sink=None if rec is None else rec[1],
            )  # fmt: skip
            if rec is not None:
                rec[1].log(_collect_line(task, attempt, shot), name="rig.collect")
        finally:
            if rec is not None:
                rec[0].close()
        if shot.fire is not None:
            break
    fire = shot.fire
    flip_t = fire.t_s if fire is not None else math.nan
    return {
        "row": shot_row(task, seed, flip_t, fire.delay_s if fire is not None else math.nan),
        "tracks": track_rows(task.shot_id, shot.records, flip_t, shot.source),
        "attempts": attempt + 1,
        "end": shot.end,
        "fire_reason": next((r.reason for r in shot.records if r.fire), ""),
        "frames": shot.summary["frames"],
        "dropped": shot.summary["dropped_frames"],
        "stale": shot.summary["stale"],
        "visible": shot.visible,
        "found": sum(r.found for r in shot.records),
        "latency": {
            k: np.array([getattr(r, k) for r in shot.records], np.float32) for k in LATENCY_FIELDS
        },
        "records": shot.records,
    }


# --- control ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlTask:
    """One aimed shot: everything a worker process needs."""

    trial: str
    model: str  # predictor name (or "oracle")
    controller: str  # sac | asac | oracle
    target: str
    start: str
    index: int
    seed: int
    bundle: str | None  # path of the controller bundle (None for the oracle)
    train_size: int = -1
    oracle_step_m: float = 0.003


@functools.lru_cache(maxsize=16)
def _bundle(path: str):
    from pipeline.models.bundle import load_bundle

    return load_bundle(path)


def make_controller(task: ControlTask, rig: SimRig | None, pf: Playfield, profile: LoopProfile):
    """The controller of ``task``: an MPC on its bundle's predictor, or the oracle (which
    plans on forks of the shot, so it needs the simulator ``rig``)."""
    if task.controller == "oracle":
        oracle = OracleController(hold_s=profile.hold_s, lead_frames=profile.lead_frames)
        plan_oracle(oracle, task, rig)
        return oracle
    if task.bundle is None:
        raise ValueError(f"the {task.controller} controller needs a controller bundle")
    return mpc_for(_bundle(task.bundle).predictor, task.target, pf, profile, task.controller)


def mpc_for(predictor, target: str, pf: Playfield, profile: LoopProfile, mode: str = "asac",
            enforce_deadline: bool = False) -> MPCController:  # fmt: skip
    """The MPC of ``profile`` aiming ``predictor``'s shots at ``target``."""
    m = profile.mpc
    return MPCController(
        predictor, target, pf, mode=mode, solver=m.solver, n=m.samples, hold_s=profile.hold_s,
        lead_frames=profile.lead_frames, enforce_deadline=enforce_deadline,
        output=profile.judging.flipper,
    )  # fmt: skip


# A fork only needs the launch phase after its flip (~0.1 s), not the whole shot's tail.
FORK_AFTER_FLIP_S = 0.2


def plan_oracle(oracle: OracleController, task: ControlTask, rig: SimRig) -> float | None:
    """Plan the oracle's flip time for ``task``'s shot on forks of it: the same shot with
    exact perception, no jitter and the nominal coil, flipped at candidate instants."""
    from pipeline.control.evaluation import flip_grid, launch_error, nominal

    prof = rig.profile
    # The forks run on truth (no pixels); the rig's tracker path only satisfies SimRig's check.
    forks = SimRig(nominal(rig.pf), prof, rig.actuator, rig.renderer, rig.tracker)
    target = rig.pf.targets[task.target].center
    after = min(prof.after_flip_s, FORK_AFTER_FLIP_S)
    dry = forks.shot(task.start, None, task.seed, truth=True, after_flip_s=after)
    grid = flip_grid(dry.records, rig.pf, dry.period_s, task.oracle_step_m, prof.lead_frames)
    if grid.size < 2:
        return None

    def outcome(t_flip: float) -> float:
        ctl = FixedTimeController(t_flip, hold_s=prof.hold_s, lead_frames=prof.lead_frames)
        fork = forks.shot(task.start, ctl, task.seed, truth=True, after_flip_s=after)
        if fork.fire is None:
            return math.nan
        e, _ = launch_error(fork.records, fork.fire.t_s, target, rig.pf, prof.judging)
        return e

    return oracle.plan(outcome, grid)


def control_shot(rig: SimRig, task: ControlTask, wrap=None, sink=None) -> dict:
    """Run and judge one aimed shot on ``rig``; its row of
    :data:`pipeline.control.evaluation.SHOTS_SCHEMA`, the latencies (us) of every decision
    the controller computed, and its frame records."""
    ctl = make_controller(task, rig, rig.pf, rig.profile)
    shot = rig.shot(task.start, ctl, task.seed, wrap=wrap, sink=sink)
    row = judge_shot(
        shot.records, shot.fire.t_s if shot.fire else math.nan,
        shot.fire.delay_s if shot.fire else math.nan, rig.pf, rig.profile.judging, task.target,
        events=shot.events,
    )  # fmt: skip
    log = getattr(ctl, "log", [])
    fired_lat = [e.latency_us for e in log if e.fire]
    row.update(
        trial=task.trial, model=task.model, controller=task.controller, start=task.start,
        train_size=task.train_size, index=task.index, seed=task.seed,
        decision_latency_us=fired_lat[0] if fired_lat else math.nan,
    )  # fmt: skip
    return {
        "row": row,
        "latency_us": np.array([e.latency_us for e in log], np.float32),
        "records": shot.records,
        "visible": shot.visible,
        "found": sum(r.found for r in shot.records),
        "end": shot.end,
    }


# --- detection share ----------------------------------------------------------------------
class DetectionWatch:
    """Counts frames with a ball in view and those the tracker found it in, and says so
    loudly (``warn``) when the share falls under the profile's ``min_detection``: a tracker
    that does not see the ball makes a session of no-flips that looks like bad luck."""

    def __init__(self, min_share: float, warn: Callable[[str], None], every: int = 5):
        self.min_share = float(min_share)
        self.warn = warn
        self.every = int(every)
        self.visible = 0
        self.found = 0
        self.shots = 0

    @property
    def share(self) -> float:
        return self.found / self.visible if self.visible else math.nan

    def add(self, visible: int, found: int) -> None:
        self.visible += int(visible)
        self.found += min(int(found), int(visible))
        self.shots += 1
        if self.shots % self.every == 0 and self.low:
            self.warn(self.message("so far"))

    @property
    def low(self) -> bool:
        return self.visible > 0 and self.share < self.min_share

    def message(self, when: str) -> str:
        return (
            f"WARNING: the tracker found the ball in only {100 * self.share:.1f}% of "
            f"{self.visible} frames with a ball in view {when} (loop.perception.min_detection "
            f"{100 * self.min_share:.0f}%): check the background model (fitted on this "
            "camera, with the profile's GI compensation), the mapping and the lighting"
        )


# --- a recorded session's own tables ----------------------------------------------------------
SESSION_FILES = (SESSION_NAME, SHOTS_NAME, TRACKS_NAME)  # what a session adds to a recording


def check_session_folder(folder: str | Path) -> None:
    """Refuse a ``--record`` folder that already holds a session's description or tables
    (an earlier session, its MCAP deleted or never written): a new session would overwrite
    them. Call it before the recorder creates anything there."""
    from rig.recorder import RecorderError

    folder = Path(folder)
    held = [n for n in SESSION_FILES if (folder / n).exists()]
    if held:
        raise RecorderError(
            f"{folder} already holds a recorded session ({', '.join(held)}): choose a new "
            "folder or delete it"
        )


class SessionTables:
    """The tables a recorded session keeps beside its MCAP (``shots.parquet`` and
    ``tracks.parquet``), rewritten atomically after every shot so that a session stopped at
    any point keeps every finished shot, and ``session.json`` (written first). A folder
    that already holds a session's files is refused (:func:`check_session_folder`)."""

    def __init__(self, folder: str | Path, info: dict, shots_schema, tracks_schema):
        check_session_folder(folder)
        self.folder = Path(folder)
        self.shots_schema, self.tracks_schema = shots_schema, tracks_schema
        self.rows: list[dict] = []
        self.tracks: dict[str, list] = {n: [] for n in tracks_schema.names}
        self.info = dict(info)
        write_json(self.folder / SESSION_NAME, {**self.info, "complete": False})

    def add(self, row: dict, tracks: dict) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from pipeline.io import atomic_write

        # A stop signal waits until both tables hold the shot: the stop line then reports
        # exactly what the folder holds, never a shot half in.
        with held_stops():
            self.rows.append(row)
            for name, values in tracks.items():
                self.tracks[name].extend(values)
            shots = pa.Table.from_pylist(self.rows, schema=self.shots_schema)
            tracks_t = pa.Table.from_pydict(self.tracks, schema=self.tracks_schema)
            for name, table in ((SHOTS_NAME, shots), (TRACKS_NAME, tracks_t)):
                atomic_write(self.folder / name, lambda tmp, t=table: pq.write_table(t, tmp))

    def close(self, facts: dict) -> None:
        write_json(self.folder / SESSION_NAME, {**self.info, **facts, "complete": True})


# --- the simulator's session set-up, for worker processes -----------------------------------
@dataclass(frozen=True)
class SimSetup:
    """What a worker process needs to build its :class:`SimRig` (picklable and hashable):
    the loop profile (JSON), the actuator, and for ``perception.kind: tracker`` the
    simulated camera (:class:`rig.perception.SimCameraSpec`)."""

    profile_json: str
    actuator: str = "sim"
    camera: object | None = None  # rig.perception.SimCameraSpec

    @classmethod
    def of(cls, profile: LoopProfile, actuator: str = "sim", camera=None) -> SimSetup:
        if profile.perception.kind == "tracker" and camera is None:
            raise ValueError("perception 'tracker' on the simulator needs its camera")
        return cls(profile.model_dump_json(), actuator, camera)

    @property
    def profile(self) -> LoopProfile:
        return LoopProfile.model_validate_json(self.profile_json)

    def rig(self) -> SimRig:
        """This process's rig of the set-up (built once: the tracker path takes seconds)."""
        return _rig(self)


@functools.lru_cache(maxsize=4)
def _rig(setup: SimSetup) -> SimRig:
    from pipeline.playfield import load_playfield
    from rig.perception import sim_tracker_path

    profile = setup.profile
    renderer = tracker = None
    if profile.perception.kind == "tracker":
        renderer, tracker = sim_tracker_path(setup.camera, profile)
    return SimRig(load_playfield(profile.playfield), profile, setup.actuator, renderer, tracker)


def lockstep_recorder_params(image_every: int):
    """Recorder settings of a lockstep run: it keeps no real time, so the recorder waits for
    room (never drops), and the recording is reproducible: no wall-clock fact in it (log
    times from a fixed start, no measured latencies, chunks ended by frame count only), so
    the same shot gives the same bytes from run to run (DVC hashes the stage's)."""
    from rig.recorder import RecorderParams

    return RecorderParams(
        block_when_full=True, reproducible=True, chunk_seconds=3600.0, image_every=image_every
    )


def shot_recorder(folder: Path, info: dict, image_every: int, renderer=None, playfield=None):
    """A (recorder, tap) recording one shot into ``folder`` (emptied first: a discarded
    attempt may have left one); a rendered camera's exact mapping goes beside it and into
    the recording (its calibration and pose), with ``playfield``'s scene."""
    import shutil

    from rig.recorder import Recorder, RecordingTap

    shutil.rmtree(folder, ignore_errors=True)
    mapping = None
    if renderer is not None:
        from pipeline.camera.mapping import PlayfieldMapping

        mapping = PlayfieldMapping.from_pose(renderer.model)
    recorder = Recorder(
        folder, lockstep_recorder_params(image_every), info, playfield=playfield, camera=mapping
    )
    if mapping is not None:
        mapping.save(folder / MAPPING_NAME)
    return recorder, RecordingTap(recorder)


def collect_worker(task: CollectTask, setup: SimSetup, record_dir=None, image_every: int = 0):
    """:func:`collect_shot` of ``task`` on this process's rig, recorded into
    ``record_dir/<shot_id>`` when given (the collect stage's per-shot recordings)."""
    rig = setup.rig()
    recorder_for = None
    if record_dir is not None:
        folder = Path(record_dir) / str(task.shot_id)

        def recorder_for(t: CollectTask, seed: int, attempt: int):
            info = {
                "stage": "collect", "shot_id": t.shot_id, "split": t.split, "start": t.start,
                "seed": seed, "attempt": attempt, "target_m": t.target_m,
                "perception": rig.profile.perception.kind, "camera_hz": rig.profile.camera_hz,
                "playfield": rig.profile.playfield,
            }  # fmt: skip
            recorder, tap = shot_recorder(folder, info, image_every, rig.renderer, rig.pf)
            tap.shot = t.shot_id
            return recorder, tap

    out = collect_shot(rig, task, recorder_for)
    out.pop("records")
    if record_dir is not None:
        out["record_bytes"] = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    return out


def control_worker(task: ControlTask, setup: SimSetup) -> dict:
    """:func:`control_shot` of ``task`` on this process's rig (the evaluate stage's)."""
    out = control_shot(setup.rig(), task)
    out.pop("records")
    return out
