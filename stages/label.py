"""dvc stage ``label``: z_F and the launch line (beta1, beta0) of every collected shot.

Reads ``datasets/shots/{shots,tracks}.parquet`` (the ``collect`` stage) and labels them
with the loop profile (params ``loop``: the Kalman filter, decision lead and launch judging
the shots were made under); writes ``datasets/labels/shots.parquet`` (SHOTS schema, labels
filled, unusable shots flagged with the reason and kept; the profile in its metadata, for
the train stage to put into each controller bundle), ``datasets/labels/tracks.parquet``
(TRACKS schema, launch frames marked "launch"), ``reports/details/label.json`` (counts per
flag reason) and ``reports/metrics/label.json`` (labelled and flagged shots, git-tracked).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from pipeline.io import atomic_write, reading, write_json
from pipeline.playfield import load_playfield
from pipeline.profile import LoopProfile, load_profile
from pipeline.shots.labels import label_shots
from pipeline.shots.schema import SHOTS, TRACKS, table
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, write_metrics

SHOTS_IN = Path("datasets/shots/shots.parquet")
TRACKS_IN = Path("datasets/shots/tracks.parquet")
SHOTS_OUT = Path("datasets/labels/shots.parquet")
TRACKS_OUT = Path("datasets/labels/tracks.parquet")
DETAILS = details_path("label")
METRICS = metrics_path("label")
PROFILE_KEY = b"loop_profile"  # the labels' schema metadata: the profile they were made with


def write_parquet(path: Path, df: pd.DataFrame, schema, metadata: dict | None = None) -> None:
    """``df`` checked against ``schema`` and written atomically (with ``metadata``)."""
    t = table({n: df[n].tolist() for n in df.columns}, schema)
    if metadata:
        t = t.replace_schema_metadata(metadata)
    atomic_write(path, lambda tmp: pq.write_table(t, tmp))


def read_parquet(path: Path, what: str) -> pd.DataFrame:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no {what}; run the stage that makes it first")
    with reading(path, what):
        return pq.read_table(path).to_pandas()


def labels_profile(path: Path) -> LoopProfile:
    """The loop profile the labels at ``path`` were made with."""
    meta = pq.read_schema(path).metadata or {}
    if PROFILE_KEY not in meta:
        raise ValueError(f"{path}: the labels carry no loop profile; run the label stage again")
    return LoopProfile.model_validate_json(meta[PROFILE_KEY])


def run(profile: LoopProfile, root: Path) -> dict:
    """Label the shots under ``root``; returns the metrics."""
    shots = read_parquet(root / SHOTS_IN, "collected shots (stage collect)")
    tracks = read_parquet(root / TRACKS_IN, "collected tracks (stage collect)")
    out, tracks, summary = label_shots(shots, tracks, load_playfield(profile.playfield), profile)
    meta = {PROFILE_KEY: profile.model_dump_json().encode()}
    write_parquet(root / SHOTS_OUT, out, SHOTS, meta)
    write_parquet(root / TRACKS_OUT, tracks, TRACKS)
    metrics = {**summary, "profile_digest": profile.digest()}
    write_json(root / DETAILS, metrics)
    write_metrics(root / METRICS, headline(metrics))
    return metrics


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: shots labelled and flagged (``rig.rehearsal`` reads
    ``labelled``)."""
    return {"labelled": details["labelled"], "flagged": details["flagged"]}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.label [--params FILE] [--root DIR]``."""
    return stage_main(
        "label",
        __doc__,
        argv,
        lambda a: run(load_profile(a.params), a.root),
        lambda m: print(json.dumps(m, indent=1)),
    )


if __name__ == "__main__":
    sys.exit(main())
