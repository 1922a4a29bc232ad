"""dvc stage ``simulate``: scripted games on every playfield -> event table and game metrics.

Reads ``params.yaml`` sections ``simulate`` and ``sim``; writes
``datasets/simulate/events.parquet`` and ``reports/details/simulate.json`` (a plain output: the
scripted games are a baseline of the table, not a result experiments compare).
Same params, same parquet bytes: every game's seed is derived from ``simulate.seed``, the
playfield's name and the game's index, whatever the number of worker processes.
"""

from __future__ import annotations

import json
import sys
import zlib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, field_validator

from pipeline.io import atomic_write
from pipeline.params import load_section
from pipeline.playfield import available_playfields, load_playfield
from pipeline.sim import events as ev
from pipeline.sim.parallel import run_parallel
from pipeline.sim.scripted import GameResult, GameTask, play_scripted_game
from stages._outputs import details_path

EVENTS_PATH = Path("datasets/simulate/events.parquet")
DETAILS_PATH = details_path("simulate")

#: The one declaration of the event table: one row per game event.
EVENTS_SCHEMA = pa.schema(
    [
        pa.field("playfield", pa.string(), nullable=False),
        pa.field("game", pa.int32(), nullable=False),  # index within the playfield's batch
        pa.field("t", pa.float64(), nullable=False),  # simulation time in the game, s
        pa.field("kind", pa.string(), nullable=False),  # one of pipeline.sim.events.KINDS
        pa.field("element", pa.string(), nullable=False),
        pa.field("value", pa.float64(), nullable=False),  # m/s, points or launch speed
        pa.field("detail", pa.string(), nullable=False),
    ]
)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SimulateParams(_Strict):
    seed: int
    playfields: Annotated[list[str], Field(min_length=1)]
    games_per_playfield: Annotated[int, Field(ge=1)]
    max_game_seconds: Annotated[float, Field(gt=0)]
    decision_hz: Annotated[float, Field(gt=0)]

    @field_validator("playfields")
    @classmethod
    def _known(cls, names: list[str]) -> list[str]:
        shipped = available_playfields()
        unknown = [n for n in names if n not in shipped]
        if unknown:
            raise ValueError(f"unknown playfield(s) {unknown}; allowed: {shipped}")
        if len(set(names)) != len(names):
            raise ValueError("playfields must not repeat")
        return names


class SimParams(_Strict):
    dt: Annotated[float, Field(gt=0, le=0.001)] = 0.001


def load_params(path: Path) -> tuple[SimulateParams, SimParams]:
    """Read and validate the ``simulate`` and ``sim`` sections of ``path``."""
    sim_p = load_section(path, "simulate", SimulateParams)
    sim = load_section(path, "sim", SimParams)
    if sim_p.decision_hz * sim.dt > 1:
        raise ValueError(
            f"{path}: key 'simulate.decision_hz' = {sim_p.decision_hz} must not "
            f"exceed the physics rate 1 / sim.dt = {1 / sim.dt:g} Hz"
        )
    return sim_p, sim


def game_seed(seed: int, playfield: str, game: int) -> int:
    """Seed of one game: depends on the stage seed, the table's name and the game's index
    only, so adding a playfield or a game leaves the other games as they were."""
    # crc32, not hash(): Python salts str hashes per process.
    ss = np.random.SeedSequence([seed, zlib.crc32(playfield.encode()), game])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def make_tasks(p: SimulateParams, sim: SimParams) -> list[GameTask]:
    """Every game of the stage, playfield by playfield."""
    return [
        GameTask(name, game_seed(p.seed, name, i), i, p.max_game_seconds, p.decision_hz, sim.dt)
        for name in p.playfields
        for i in range(p.games_per_playfield)
    ]


def events_table(results: Sequence[GameResult]) -> pa.Table:
    """All games' events as one table of :data:`EVENTS_SCHEMA`."""
    cols: dict[str, list] = {f.name: [] for f in EVENTS_SCHEMA}
    for r in results:
        n = len(r.events)
        cols["playfield"] += [r.task.playfield] * n
        cols["game"] += [r.task.game] * n
        for e in r.events:
            cols["t"].append(e.t)
            cols["kind"].append(e.kind)
            cols["element"].append(e.element)
            cols["value"].append(e.value)
            cols["detail"].append(e.detail)
    return pa.Table.from_pydict(cols, schema=EVENTS_SCHEMA)


def metrics(results: Sequence[GameResult]) -> dict:
    """Per playfield: games, mean score, mean game length, drains, target hits, speed."""
    out: dict[str, dict] = {}
    for name in dict.fromkeys(r.task.playfield for r in results):
        mine = [r for r in results if r.task.playfield == name]
        kinds = Counter()
        flips = 0
        hits = dict.fromkeys(load_playfield(name).targets, 0)
        for r in mine:
            for e in r.events:
                kinds[e.kind] += 1
                if e.kind == ev.TARGET_HIT:
                    hits[e.element] = hits.get(e.element, 0) + 1
                elif e.kind == ev.FLIPPER and e.detail == "pressed":
                    flips += 1
        out[name] = {
            "games": len(mine),
            "games_finished": sum(r.game_over for r in mine),
            "mean_score": float(np.mean([r.score for r in mine])),
            "mean_game_s": float(np.mean([r.sim_s for r in mine])),
            "drains": kinds[ev.DRAIN],
            "flips": flips,
            "target_hits": hits,
        }
    return out


def run(params_path: Path, root: Path, processes: int | None = None, progress: bool = True) -> dict:
    """Play every game of the stage and write its outputs under ``root``; returns metrics."""
    p, sim = load_params(params_path)
    tasks = make_tasks(p, sim)
    results = run_parallel(
        play_scripted_game, tasks, processes=processes, progress=progress, desc="simulate"
    )
    table = events_table(results)
    atomic_write(root / EVENTS_PATH, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    report = metrics(results)
    text = json.dumps(report, indent=2, sort_keys=True) + "\n"
    atomic_write(root / DETAILS_PATH, lambda tmp: Path(tmp).write_text(text))
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.simulate [--params FILE] [--root DIR] [-j N]``
    (-j: worker processes, default one per core; results do not depend on it)."""
    from stages._cli import stage_main

    return stage_main(
        "simulate",
        __doc__,
        argv,
        lambda a: run(a.params, a.root, a.processes, progress=not a.no_progress),
        _print,
        processes=True,
    )


def _print(report: dict) -> None:
    for name, m in report.items():
        print(
            f"simulate: {name}: {m['games']} games, mean score {m['mean_score']:.0f}, "
            f"mean length {m['mean_game_s']:.1f} s, {m['drains']} drains"
        )


if __name__ == "__main__":
    sys.exit(main())
