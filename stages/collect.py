"""dvc stage ``collect``: rolling shots through the rig loop on the simulator (thesis 5.1.2).

For each start of the rolling-shot scenario (three ramp drops and cradled), ``train_shots``
+ ``validation_shots`` shots go through the same rig loop the hardware uses, with the
simulated camera and actuator: frames at ``camera_hz``, the flip fired at a frame edge plus
a delay (Figure 5.6). The collection controller fires when the ball reaches a target
distance along the flipper; the targets sweep ``sweep_m`` evenly (one per stratum, per start
and split), which spreads the shots evenly over the shot region. A shot in which the flipper
never fired is run again from a new seed, up to ``max_attempts``; one that still does not
fire is kept with flags ``no_flip`` and counted, never dropped.

With ``record`` (default), the rig's recorder (:class:`rig.recorder.Recorder` through a
:class:`rig.recorder.RecordingTap`, as ``rig collect --record`` does) records the kept attempt
of each shot into ``datasets/shots/recordings/<shot_id>/`` (recording.mcap, tracks/,
summary.json). The run is lockstep, so the recorder waits for room instead of dropping.
Truth-only frames carry no pixels and store no image; rendered frames (``perception:
tracker``) store every image, with the camera's mapping.yaml beside the recording.

Writes ``datasets/shots/shots.parquet`` (SHOTS; z_F and the labels are NaN and flags
``unlabelled``: the ``label`` stage fills them), ``datasets/shots/tracks.parquet`` (TRACKS;
phase ``approach`` before the flip reaches the coil, ``after`` from then on) and
``reports/metrics/collect.json``. Same params, same tables, whatever the worker count:
every shot's seed derives from ``collect.seed``, its start, split and index. A recording's
messages and track rows are the same too, bar its wall-clock facts (the ``created`` metadata
and the loop's latency split).
"""

from __future__ import annotations

import functools
import math
import os
import shutil
import sys
import time
import zlib
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pipeline.io import atomic_write, write_json
from pipeline.params import load_section
from pipeline.playfield import available_playfields, load_playfield
from pipeline.shots.scenario import ScenarioParams, SweepController, sweep_positions
from pipeline.shots.schema import SHOTS, SPLITS, STARTS, TRACKS, table
from pipeline.sim.parallel import run_parallel
from rig.loop import LATENCY_FIELDS, latency_percentiles, run_sim_shot, shot_seeds
from rig.perception import (
    DEFAULT_SIGMA_M,
    TruthNoisePerception,
    reseed_renderer,
    shared_tracker_path,
)
from rig.recorder import Recorder, RecorderParams, RecordingTap
from stages._cli import stage_main
from stages._machine import tracker_machine

SHOTS_PATH = Path("datasets/shots/shots.parquet")
TRACKS_PATH = Path("datasets/shots/tracks.parquet")
RECORDINGS_PATH = Path("datasets/shots/recordings")  # one recording folder per shot_id
METRICS_PATH = Path("reports/metrics/collect.json")
UNLABELLED = "unlabelled"
NO_FLIP = "no_flip"


class CollectParams(BaseModel):
    """params.yaml ``collect:``; every field documented there."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = 20261214
    playfield: str = "default"
    perception: Literal["truth_noise", "tracker"] = "truth_noise"
    # the tracker's measured error (rig.perception.DEFAULT_SIGMA_M)
    noise_sigma_m: Annotated[float, Field(ge=0, le=0.05)] = DEFAULT_SIGMA_M
    camera_hz: Annotated[float, Field(gt=0, le=1000)] = 50.0
    actuator_jitter_s: Annotated[float, Field(ge=0, lt=1e-3)] = 0.5e-6
    train_shots: Annotated[int, Field(ge=1)] = 120
    validation_shots: Annotated[int, Field(ge=1)] = 80
    starts: Annotated[list[str], Field(min_length=1)] = list(STARTS)
    sweep_m: tuple[float, float] = (0.0, 0.07)
    hold_s: Annotated[float, Field(gt=0, le=2)] = 0.3
    after_flip_s: Annotated[float, Field(gt=0)] = 0.4
    timeout_s: Annotated[float, Field(gt=0)] = 4.0
    max_attempts: Annotated[int, Field(ge=1)] = 3
    processes: Annotated[int, Field(ge=1)] = 2
    record: bool = True
    # perception tracker: store every k-th rendered frame's image (0: none); a 2048x1140
    # JPEG is ~0.33 MB, so every frame would be ~30 MB a shot
    record_image_every: Annotated[int, Field(ge=0)] = 10

    @field_validator("playfield")
    @classmethod
    def _known_playfield(cls, name: str) -> str:
        if name not in available_playfields():
            raise ValueError(f"unknown playfield '{name}'; allowed: {available_playfields()}")
        return name

    @field_validator("starts")
    @classmethod
    def _known_starts(cls, starts: list[str]) -> list[str]:
        bad = [s for s in starts if s not in STARTS]
        if bad or len(set(starts)) != len(starts):
            raise ValueError(f"starts must be distinct names from {list(STARTS)}, got {starts}")
        return starts

    @model_validator(mode="after")
    def _sweep(self) -> CollectParams:
        lo, hi = self.sweep_m
        if not hi > lo:
            raise ValueError(f"sweep_m = {list(self.sweep_m)} must be [low, high] with high > low")
        return self


@dataclass(frozen=True)
class ShotTask:
    """One shot to collect: everything a worker process needs."""

    shot_id: int
    split: str
    start: str
    index: int  # within its start and split
    target_m: float  # distance along the bat at which the flip is aimed
    p: CollectParams
    machine: str = ""  # perception tracker: stages._machine.tracker_machine


def shot_seed(seed: int, start: str, split: str, index: int, attempt: int) -> int:
    """Seed of one attempt of one shot (crc32 of names: str hashes are salted per process)."""
    ss = np.random.SeedSequence(
        [seed, zlib.crc32(start.encode()), zlib.crc32(split.encode()), index, attempt]
    )
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def make_tasks(p: CollectParams, machine: str = "") -> list[ShotTask]:
    """Every shot of the stage, start by start, train before validation; ``machine`` is
    the perception path of ``perception: tracker``."""
    tasks = []
    for start in p.starts:
        for split, n in zip(SPLITS, (p.train_shots, p.validation_shots), strict=True):
            rng = np.random.default_rng(
                [p.seed, zlib.crc32(start.encode()), zlib.crc32(split.encode())]
            )
            targets = sweep_positions(n, *p.sweep_m, rng)
            for i, target in enumerate(targets):
                tasks.append(ShotTask(len(tasks), split, start, i, float(target), p, machine))
    return tasks


@functools.lru_cache(maxsize=4)
def _playfield(name: str):
    return load_playfield(name)


# Lockstep: the loop keeps no real time, so the recorder waits for room (never drops), and
# chunks end by frame count only (not by wall time), so that a recording's parts are the same
# from run to run. Truth-only frames have an empty image, which the recorder never stores.
RECORDER = RecorderParams(block_when_full=True, chunk_seconds=3600.0)


def _start_recording(task: ShotTask, folder: Path, seed: int, attempt: int, renderer):
    """A recorder into ``folder`` (emptied first: a discarded attempt may have left one)."""
    p = task.p
    shutil.rmtree(folder, ignore_errors=True)
    info = {
        "stage": "collect",
        "shot_id": task.shot_id,
        "split": task.split,
        "start": task.start,
        "seed": seed,
        "attempt": attempt,
        "target_m": task.target_m,
        "perception": p.perception,
        "camera_hz": p.camera_hz,
        "playfield": p.playfield,
    }
    params = RECORDER.model_copy(update={"image_every": p.record_image_every})
    recorder = Recorder(folder, params, info)
    if renderer is not None:
        # The rendering camera's exact mapping, for `rig replay` of this recording.
        from pipeline.camera.mapping import PlayfieldMapping
        from rig.commands.shots import MAPPING_NAME

        PlayfieldMapping.from_pose(renderer.model).save(folder / MAPPING_NAME)
    tap = RecordingTap(recorder)
    tap.shot = task.shot_id
    return recorder, tap


class _Held:
    """Truth-only perception and loop sink that hold an attempt's frames and records (no
    pixels: a few hundred small objects) until the attempt is kept, then hand them to a
    RecordingTap in the order the loop made them. The recorder's writer thread so runs after
    the loop, not beside it: the loop's latency split stays what it is without recording."""

    def __init__(self, perception):
        self.inner = perception
        self.source = perception.source
        self.items: list = []  # (frame, None) as perception sees it, (None, record) after

    def measure(self, frame):
        self.items.append((frame, None))
        return self.inner.measure(frame)

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, rec) -> None:
        self.items.append((None, rec))

    def replay(self, tap: RecordingTap) -> None:
        for frame, rec in self.items:
            if frame is not None:
                tap.saw(frame)
            else:
                tap(rec)


def _folder_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def collect_shot(task: ShotTask, record_dir: Path | None = None) -> dict:
    """Run one shot (retrying one that never fired); its SHOTS row, TRACKS rows and facts.
    With ``record_dir``, the kept attempt is recorded into ``record_dir/<shot_id>``."""
    p = task.p
    pf = _playfield(p.playfield)
    scenario = ScenarioParams(after_flip_s=p.after_flip_s, timeout_s=p.timeout_s)
    renderer = perception = None
    folder = None if record_dir is None else Path(record_dir) / str(task.shot_id)
    for attempt in range(p.max_attempts):
        seed = shot_seed(p.seed, task.start, task.split, task.index, attempt)
        if p.perception == "tracker":
            # Built once per worker process and shared by its shots; every shot restarts
            # the renderer's noise from its own seed and the tracker from scratch.
            renderer, perception = shared_tracker_path(p.playfield, p.camera_hz, task.machine)
            reseed_renderer(renderer, seed)
        held = recorder = sink = None
        if folder is not None and renderer is None:
            # What run_sim_shot builds when given none, built here to be seen.
            perception = sink = held = _Held(
                TruthNoisePerception(p.noise_sigma_m, shot_seeds(seed)[1])
            )
        elif folder is not None:
            # Rendered frames are too large to hold for a whole shot: recorded as they come.
            recorder, tap = _start_recording(task, folder, seed, attempt, renderer)
            perception, sink = tap.perception(perception), tap
        ctl = SweepController(pf, task.target_m, hold_s=p.hold_s)
        try:
            shot = run_sim_shot(
                pf,
                task.start,
                ctl,
                seed,
                perception=perception,
                renderer=renderer,
                sigma_m=p.noise_sigma_m,
                camera_hz=p.camera_hz,
                jitter_s=p.actuator_jitter_s,
                scenario=scenario,
                sink=sink,
            )
        finally:
            if recorder is not None:
                recorder.close()
        if shot.fire is not None:
            break
    if held is not None:
        recorder, tap = _start_recording(task, folder, seed, attempt, None)
        with recorder:
            held.replay(tap)
    recorded = {"recorded": False, "record_bytes": 0}
    if folder is not None:
        recorded = {"recorded": True, "record_bytes": _folder_bytes(folder)}
    fire = shot.fire
    flip_t = fire.t_s if fire is not None else math.nan
    fire_reason = next((r.reason for r in shot.records if r.fire), "")
    row = {
        "shot_id": task.shot_id,
        "split": task.split,
        "start": task.start,
        "seed": seed,
        "flip_time": flip_t,
        "flip_delay": fire.delay_s if fire is not None else math.nan,
        **dict.fromkeys(("x_F", "y_F", "xdot_F", "ydot_F", "beta1", "beta0"), math.nan),
        "launch_points": 0,
        "flags": UNLABELLED if fire is not None else NO_FLIP,
    }
    found = [r for r in shot.records if r.found]
    tracks = {
        "shot_id": [task.shot_id] * len(found),
        "t": [r.t for r in found],
        "u": [r.u for r in found],
        "v": [r.v for r in found],
        "x": [r.x for r in found],
        "y": [r.y for r in found],
        "phase": ["approach" if not (r.t >= flip_t) else "after" for r in found],
        "source": [shot.source] * len(found),
    }
    lat = {k: np.array([getattr(r, k) for r in shot.records], np.float32) for k in LATENCY_FIELDS}
    return {
        "row": row,
        "tracks": tracks,
        "attempts": attempt + 1,
        "end": shot.end,
        "fire_reason": fire_reason,
        "frames": shot.summary["frames"],
        "dropped": shot.summary["dropped_frames"],
        "stale": shot.summary["stale"],
        "latency": lat,
        **recorded,
    }


def metrics(p: CollectParams, results: Sequence[dict], wall_s: float) -> dict:
    """Counts per start and split, retries, end reasons, dropped frames, latencies."""
    counts = {s: dict.fromkeys(SPLITS, 0) for s in p.starts}
    no_flip = {s: 0 for s in p.starts}
    ends: Counter[str] = Counter()
    fires: Counter[str] = Counter()
    stale: Counter[str] = Counter()
    for r in results:
        row = r["row"]
        counts[row["start"]][row["split"]] += 1
        no_flip[row["start"]] += row["flags"] == NO_FLIP
        ends[r["end"]] += 1
        fires[r["fire_reason"] or "none"] += 1
        stale.update(r["stale"])
    lat = {k: np.concatenate([r["latency"][k] for r in results]) for k in LATENCY_FIELDS}
    return {
        "shots": len(results),
        "counts": counts,
        "no_flip": no_flip,
        "retried_shots": sum(r["attempts"] > 1 for r in results),
        "end_reasons": dict(sorted(ends.items())),
        "fire_reasons": dict(sorted(fires.items())),
        "frames": int(sum(r["frames"] for r in results)),
        "dropped_frames": int(sum(r["dropped"] for r in results)),
        "stale_decisions": dict(stale),
        "latency_us": latency_percentiles(lat),
        "camera_hz": p.camera_hz,
        "perception": p.perception,
        "recordings": int(sum(r.get("recorded", False) for r in results)),
        "recordings_mb": round(sum(r.get("record_bytes", 0) for r in results) / 1e6, 3),
        "wall_s": wall_s,
    }


def run(params_path: Path, root: Path, processes: int | None = None, progress: bool = True) -> dict:
    """Collect every shot and write the stage's outputs under ``root``; returns metrics."""
    p = load_section(params_path, "collect", CollectParams)
    machine = tracker_machine(params_path, root) if p.perception == "tracker" else ""
    tasks = make_tasks(p, machine)
    # The stage rewrites all its outputs: a stale recordings folder goes first, the new one
    # is written beside it and renamed into place once every shot is in.
    final = root / RECORDINGS_PATH
    partial = final.with_name(final.name + ".partial")
    for folder in (final, partial):
        shutil.rmtree(folder, ignore_errors=True)
    partial.mkdir(parents=True)
    t0 = time.perf_counter()
    results = run_parallel(
        collect_shot,
        tasks,
        processes=processes or p.processes,
        progress=progress,
        desc="collect",
        record_dir=partial if p.record else None,
    )
    wall = time.perf_counter() - t0
    os.replace(partial, final)  # empty without ``record``: the dvc out exists all the same
    shots = table([r["row"] for r in results], SHOTS)
    cols = {name: [v for r in results for v in r["tracks"][name]] for name in TRACKS.names}
    tracks = table(cols, TRACKS)
    for path, tab in ((SHOTS_PATH, shots), (TRACKS_PATH, tracks)):
        atomic_write(root / path, lambda tmp, tab=tab: pq.write_table(tab, tmp, compression="zstd"))
    report = metrics(p, results, wall)
    write_json(root / METRICS_PATH, report)
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.collect [--params FILE] [--root DIR] [-j N]``."""
    return stage_main(
        "collect",
        __doc__,
        argv,
        lambda a: run(a.params, a.root, a.processes, progress=not a.no_progress),
        _print,
        processes=True,
    )


def _print(m: dict) -> None:
    tot = m["latency_us"]["total_us"]
    print(
        f"collect: {m['shots']} shots ({sum(m['no_flip'].values())} without a flip), "
        f"{m['frames']} frames, {m['dropped_frames']} dropped, loop latency p50 "
        f"{tot['p50']:.0f} us p99 {tot['p99']:.0f} us, {m['recordings']} recordings "
        f"({m['recordings_mb']:.1f} MB), {m['wall_s']:.1f} s"
    )


if __name__ == "__main__":
    sys.exit(main())
