"""dvc stage ``collect``: the rolling shots of thesis 5.1.2, made or read.

``collect.source: sim`` runs the rig's collection session (:mod:`rig.session`) on the
simulator, with the loop profile of params ``loop``: for each start of the rolling-shot
scenario (three ramp drops and cradled), ``train_shots`` + ``validation_shots`` shots, their
flips swept evenly over ``sweep_m`` along the bat; the same shots, seed for seed, as
``rig collect --camera sim`` makes. A shot that never fired is run again from a new seed,
up to ``max_attempts``; one that still does not fire is kept with flag ``no_flip``. With
``record`` each shot's kept attempt is recorded into ``datasets/shots/recordings/<shot_id>/``.

``collect.source: sessions`` reads the folders ``rig collect --record`` wrote on a machine
(``collect.sessions``) instead (:mod:`pipeline.shots.sessions`), refusing any made under
another loop profile or playfield; ``dvc repro`` then labels, trains and reports real data
unchanged.

Writes ``datasets/shots/shots.parquet`` (SHOTS; z_F and the labels are NaN and flags
``unlabelled``: the ``label`` stage fills them), ``datasets/shots/tracks.parquet`` (TRACKS)
``reports/details/collect.json`` (counts, end reasons, latencies, wall time) and
``reports/metrics/collect.json`` (the shot count, git-tracked). Same params, same tables,
whatever the worker count.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pipeline.io import atomic_write, write_json
from pipeline.params import load_section
from pipeline.profile import LoopProfile, load_profile
from pipeline.shots.schema import NO_FLIP, SHOTS, SPLITS, STARTS, TRACKS, table
from pipeline.sim.parallel import run_parallel
from rig.loop import LATENCY_FIELDS, latency_percentiles
from rig.session import CollectPlan, SimSetup, collect_tasks, collect_worker
from stages._outputs import details_path, metrics_path, write_metrics

SHOTS_PATH = Path("datasets/shots/shots.parquet")
TRACKS_PATH = Path("datasets/shots/tracks.parquet")
RECORDINGS_PATH = Path("datasets/shots/recordings")  # one recording folder per shot_id
DETAILS_PATH = details_path("collect")
METRICS_PATH = metrics_path("collect")
MODEL_PATH = Path("datasets/background/model.npz")  # the background stage's (tracker)


class CollectParams(BaseModel):
    """params.yaml ``collect:``; every field documented there."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    source: Literal["sim", "sessions"] = "sim"
    sessions: list[str] = []
    seed: int = 20261214
    train_shots: Annotated[int, Field(ge=1)] = 120
    validation_shots: Annotated[int, Field(ge=0)] = 80
    starts: Annotated[list[str], Field(min_length=1)] = list(STARTS)
    sweep_m: tuple[float, float] = (0.0, 0.07)
    max_attempts: Annotated[int, Field(ge=1)] = 3
    processes: Annotated[int, Field(ge=1)] = 2
    record: bool = True
    # perception tracker: store every k-th rendered frame's image (0: none); a 2048x1140
    # JPEG is ~0.33 MB, so every frame would be ~30 MB a shot
    record_image_every: Annotated[int, Field(ge=0)] = 10

    @field_validator("starts")
    @classmethod
    def _known_starts(cls, starts: list[str]) -> list[str]:
        bad = [s for s in starts if s not in STARTS]
        if bad or len(set(starts)) != len(starts):
            raise ValueError(f"starts must be distinct names from {list(STARTS)}, got {starts}")
        return starts

    @field_validator("sweep_m")
    @classmethod
    def _sweep(cls, sweep: tuple[float, float]) -> tuple[float, float]:
        lo, hi = sweep
        if not hi > lo:
            raise ValueError(f"{list(sweep)} must be [LO, HI] (m along the bat) with LO < HI")
        return sweep

    @model_validator(mode="after")
    def _sessions(self) -> CollectParams:
        if self.source == "sessions" and not self.sessions:
            raise ValueError("source 'sessions' needs the session folders in collect.sessions")
        if self.source == "sim" and self.sessions:
            # Listed sessions that the simulator run would silently leave unread.
            raise ValueError(
                f"collect.sessions lists {self.sessions} but collect.source is 'sim': set "
                "collect.source: sessions to read them, or empty collect.sessions"
            )
        check_session_paths(self.sessions, "collect.sessions")
        return self

    def plan(self) -> CollectPlan:
        return CollectPlan(
            self.seed, tuple(self.starts), self.train_shots, self.validation_shots,
            tuple(self.sweep_m), self.max_attempts,
        )  # fmt: skip


SESSIONS_DIR = "sessions"  # the stages' declared dependency: recorded sessions live under it


def check_session_paths(paths, key: str) -> None:
    """Session folders must lie under ``sessions/``, the folder dvc.yaml declares as the
    collect and evaluate stages' dependency (otherwise a new recording would not rerun them)."""
    bad = [s for s in paths if Path(s).parts[:1] != (SESSIONS_DIR,) or ".." in Path(s).parts]
    if bad:
        raise ValueError(
            f"{key}: {bad} must be folders under {SESSIONS_DIR}/ (e.g. {SESSIONS_DIR}/day1), "
            "the folder dvc.yaml declares as the stage's dependency"
        )


def check_sim_plan(p: CollectParams, profile: LoopProfile) -> None:
    """Refuse a plan the simulated table cannot play, before any shot: a sweep off the bat,
    a camera rate that is no whole number of physics steps."""
    from pipeline.control.sweep import check_on_bat
    from pipeline.playfield import load_playfield
    from pipeline.profile import check_frame_rate

    pf = load_playfield(profile.playfield)
    check_frame_rate(profile, pf)
    for end, value in zip(("LO", "HI"), p.sweep_m, strict=True):
        check_on_bat(pf, value, f"collect.sweep_m {end}")


def sim_setup(params_path: Path, root: Path, profile: LoopProfile, actuator: str = "sim"):
    """The simulator of the stages: for ``perception.kind: tracker`` the synthetic camera of
    params ``camera:`` and the background stage's model (a ValueError when it has not run)."""
    camera = None
    if profile.perception.kind == "tracker":
        from rig.perception import sim_camera_spec

        model = Path(root) / MODEL_PATH
        if not model.is_file():
            raise ValueError(
                f"{model} is missing: perception 'tracker' uses the background stage's model; "
                "run `dvc repro background` (or python -m stages.background) first"
            )
        camera = sim_camera_spec(params_path, model, profile)
    return SimSetup.of(profile, actuator, camera)


def metrics(results: Sequence[dict], profile: LoopProfile, starts, wall_s: float) -> dict:
    """Counts per start and split, retries, end reasons, dropped frames, detection."""
    counts = {s: dict.fromkeys(SPLITS, 0) for s in starts}
    no_flip = {s: 0 for s in starts}
    ends: Counter[str] = Counter()
    fires: Counter[str] = Counter()
    stale: Counter[str] = Counter()
    for r in results:
        row = r["row"]
        counts.setdefault(row["start"], dict.fromkeys(SPLITS, 0))[row["split"]] += 1
        no_flip[row["start"]] = no_flip.get(row["start"], 0) + (row["flags"] == NO_FLIP)
        ends[r.get("end", "recorded")] += 1
        fires[r.get("fire_reason") or "none"] += 1
        stale.update(r.get("stale", {}))
    lat = {
        k: np.concatenate([r["latency"][k] for r in results if "latency" in r] or [np.empty(0)])
        for k in LATENCY_FIELDS
    }
    visible = sum(r.get("visible", 0) for r in results)
    found = sum(min(r.get("found", 0), r.get("visible", 0)) for r in results)
    return {
        "shots": len(results),
        "counts": counts,
        "no_flip": no_flip,
        "retried_shots": sum(r.get("attempts", 1) > 1 for r in results),
        "end_reasons": dict(sorted(ends.items())),
        "fire_reasons": dict(sorted(fires.items())),
        "frames": int(sum(r.get("frames", 0) for r in results)),
        "dropped_frames": int(sum(r.get("dropped", 0) for r in results)),
        "stale_decisions": dict(stale),
        "latency_us": latency_percentiles(lat),
        "detection": found / visible if visible else None,
        "camera_hz": profile.camera_hz,
        "perception": profile.perception.kind,
        "profile_digest": profile.digest(),
        "recordings": int(sum("record_bytes" in r for r in results)),
        "recordings_mb": round(sum(r.get("record_bytes", 0) for r in results) / 1e6, 3),
        "wall_s": wall_s,
    }


def run(params_path: Path, root: Path, processes: int | None = None, progress: bool = True) -> dict:
    """Collect (or read) every shot and write the stage's outputs under ``root``."""
    profile = load_profile(params_path)
    p = load_section(params_path, "collect", CollectParams)
    final = root / RECORDINGS_PATH
    partial = final.with_name(final.name + ".partial")
    t0 = time.perf_counter()
    if p.source == "sessions":
        from pipeline.shots.sessions import read_collect_sessions

        # Every session is read and checked, and every table and figure made, before the
        # stage touches its outputs: a refused session leaves them as they were.
        shots, tracks, results = read_collect_sessions(
            [root / s for s in p.sessions], profile, p.starts
        )
        report = metrics(results, profile, p.starts, time.perf_counter() - t0)
        shutil.rmtree(final, ignore_errors=True)
        shutil.rmtree(partial, ignore_errors=True)
        final.mkdir(parents=True)  # the recordings stay in their session folders
    else:
        check_sim_plan(p, profile)
        setup = sim_setup(params_path, root, profile)
        tasks = collect_tasks(p.plan())
        # The stage rewrites all its outputs: a stale recordings folder goes first, the new
        # one is written beside it and renamed into place once every shot is in.
        for folder in (final, partial):
            shutil.rmtree(folder, ignore_errors=True)
        partial.mkdir(parents=True)
        results = run_parallel(
            collect_worker, tasks, processes=processes or p.processes, progress=progress,
            desc="collect", setup=setup, record_dir=partial if p.record else None,
            image_every=p.record_image_every,
        )  # fmt: skip
        os.replace(partial, final)  # empty without ``record``: the dvc out exists all the same
        shots = table([r["row"] for r in results], SHOTS)
        cols = {name: [v for r in results for v in r["tracks"][name]] for name in TRACKS.names}
        tracks = table(cols, TRACKS)
        report = metrics(results, profile, p.starts, time.perf_counter() - t0)
    for path, tab in ((SHOTS_PATH, shots), (TRACKS_PATH, tracks)):
        atomic_write(root / path, lambda tmp, tab=tab: pq.write_table(tab, tmp, compression="zstd"))
    report["source"] = p.source
    write_json(root / DETAILS_PATH, report)
    write_metrics(root / METRICS_PATH, headline(report))
    return report


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: how many shots were collected (``rig.rehearsal`` reads
    it too)."""
    return {"shots": details["shots"]}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.collect [--params FILE] [--root DIR] [-j N]``."""
    from stages._cli import stage_main

    return stage_main(
        "collect",
        __doc__,
        argv,
        lambda a: run(a.params, a.root, a.processes, progress=not a.no_progress),
        _print,
        processes=True,
    )


def _print(m: dict) -> None:
    det = "" if m["detection"] is None else f", ball found in {100 * m['detection']:.1f}% of view"
    print(
        f"collect ({m['source']}): {m['shots']} shots ({sum(m['no_flip'].values())} without a "
        f"flip), {m['frames']} frames, {m['dropped_frames']} dropped{det}, {m['recordings']} "
        f"recordings ({m['recordings_mb']:.1f} MB), {m['wall_s']:.1f} s"
    )


if __name__ == "__main__":
    sys.exit(main())
