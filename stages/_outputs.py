"""Where the stages write their reports, and how (issue 21).

Each stage writes two JSON files:

- ``reports/details/<stage>.json``: everything it measured, timings and copies of its params
  included. A plain DVC output (cached, git-ignored), read by the report stage.
- ``reports/metrics/<stage>.json``: its few headline numbers, the ones people compare between
  experiments. A DVC metric with ``cache: false`` that git tracks (DVC's get-started layout), so
  that ``dvc exp show`` and ``dvc metrics diff`` show them for every commit and experiment.
  Only numbers, no wall-clock figures, rounded to :data:`DIGITS` significant digits (the last
  bits of a float differ between machines; the file must not).

The curves people compare (``dvc plots show`` / ``diff``) are small CSV files under
``reports/plots/<stage>/``, also git-tracked; ``dvc.yaml``'s top-level ``plots:`` draws them.

Where a stage's outputs came from (commit, dirty flag, dates, the environment against the
lock) is no part of any of these: :func:`stages._cli.stage_main` writes it beside them, in
``datasets/provenance/<stage>.json`` (:mod:`pipeline.provenance`; no DVC output, git-ignored),
so that the hashed outputs keep the same bytes from the same commit.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from pipeline.io import atomic_write, write_json

DETAILS_DIR = Path("reports/details")
METRICS_DIR = Path("reports/metrics")
PLOTS_DIR = Path("reports/plots")
DIGITS = 6


def details_path(stage: str) -> Path:
    return DETAILS_DIR / f"{stage}.json"


def metrics_path(stage: str) -> Path:
    return METRICS_DIR / f"{stage}.json"


def plots_dir(stage: str) -> Path:
    return PLOTS_DIR / stage


def rounded(value, digits: int = DIGITS):
    """``value`` with every float rounded to ``digits`` significant digits (NaN: None)."""
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v, digits) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    v = float(value)
    if not math.isfinite(v):
        return None
    return float(f"{v:.{digits}g}")


def write_metrics(path: Path, headline: dict) -> dict:
    """Write the headline metrics (rounded) to ``path``; returns what was written."""
    out = rounded(headline)
    write_json(path, out)
    return out


def lowest(values) -> float | None:
    """The smallest of ``values`` that is a number (None when none is)."""
    nums = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return min(nums) if nums else None


def write_csv(path: Path, df: pd.DataFrame) -> Path:
    """A plot file: ``df`` as CSV with 6 significant digits, atomically."""
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False, float_format="%.6g"))
    return path
