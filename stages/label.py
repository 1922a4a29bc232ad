"""dvc stage ``label``: z_F and the launch line (beta1, beta0) of every collected shot.

Reads ``datasets/shots/{shots,tracks}.parquet`` (the ``collect`` stage), writes
``datasets/labels/shots.parquet`` (SHOTS schema, labels filled, unusable shots flagged with
the reason and kept), ``datasets/labels/tracks.parquet`` (TRACKS schema, launch frames
marked "launch") and ``reports/metrics/label.json`` (counts per flag reason).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from pipeline.io import atomic_write, write_json
from pipeline.params import load_section
from pipeline.playfield import load_playfield
from pipeline.shots.labels import LabelParams, label_shots
from pipeline.shots.schema import SHOTS, TRACKS, table
from stages._cli import stage_main

SHOTS_IN = Path("datasets/shots/shots.parquet")
TRACKS_IN = Path("datasets/shots/tracks.parquet")
SHOTS_OUT = Path("datasets/labels/shots.parquet")
TRACKS_OUT = Path("datasets/labels/tracks.parquet")
METRICS = Path("reports/metrics/label.json")


def write_parquet(path: Path, df: pd.DataFrame, schema) -> None:
    """``df`` checked against ``schema`` and written atomically."""
    t = table({n: df[n].tolist() for n in df.columns}, schema)
    atomic_write(path, lambda tmp: pq.write_table(t, tmp))


def read_parquet(path: Path, what: str) -> pd.DataFrame:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no {what}; run the stage that makes it first")
    return pq.read_table(path).to_pandas()


def run(p: LabelParams, root: Path) -> dict:
    """Label the shots under ``root``; returns the metrics."""
    shots = read_parquet(root / SHOTS_IN, "collected shots (stage collect)")
    tracks = read_parquet(root / TRACKS_IN, "collected tracks (stage collect)")
    out, tracks, summary = label_shots(shots, tracks, load_playfield(p.playfield), p)
    write_parquet(root / SHOTS_OUT, out, SHOTS)
    write_parquet(root / TRACKS_OUT, tracks, TRACKS)
    metrics = {**summary, "params": p.model_dump()}
    write_json(root / METRICS, metrics)
    return metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.label [--params FILE] [--root DIR]``."""
    return stage_main(
        "label",
        __doc__,
        argv,
        lambda a: run(load_section(a.params, "label", LabelParams), a.root),
        lambda m: print(json.dumps({k: v for k, v in m.items() if k != "params"}, indent=1)),
    )


if __name__ == "__main__":
    sys.exit(main())
