"""dvc stage ``pca``: principal components of the shot states z_F (thesis 5.3.1).

The thesis found two components of z holding more than 90% of its variance and drew data
and models in that plane (PC1, PC2). z is standardised first (positions in m and speeds in
m/s would otherwise weigh by their units). Writes ``reports/details/pca.json`` (explained
variance, components, the standardisation: enough to project any z or map a PC grid back
to z), ``reports/metrics/pca.json`` (the variance the components explain, git-tracked) and
``datasets/pca/points.parquet`` (each usable shot in PC1/PC2 with its labels), from which
the report draws the scatter coloured by beta1.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from pipeline.io import atomic_write, read_parquet, write_json
from pipeline.models.pca import fit_pca, project
from pipeline.params import load_section
from pipeline.shots.labels import Z_COLUMNS, arrays, labelled
from stages._cli import stage_main
from stages._outputs import details_path, metrics_path, write_metrics

SHOTS_IN = Path("datasets/labels/shots.parquet")
POINTS = Path("datasets/pca/points.parquet")
DETAILS = details_path("pca")
METRICS = metrics_path("pca")


class PCAParams(BaseModel):
    """The ``pca`` section of params.yaml."""

    model_config = ConfigDict(extra="forbid")
    components: int = Field(2, ge=1, le=4)
    standardise: bool = True
    threshold: float = Field(0.9, gt=0, le=1)  # the thesis' "more than 90%" check


def run(p: PCAParams, root: Path) -> dict:
    path = root / SHOTS_IN
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no labelled shots; run the label stage first")
    shots = labelled(read_parquet(path, "labelled shot table (stage label)"))
    Z, Y = arrays(shots)
    pca = fit_pca(Z, p.components, p.standardise)
    P = project(pca, Z)
    points = shots[["shot_id", "split", "start", "beta1", "beta0"]].reset_index(drop=True)
    for k in range(p.components):
        points[f"pc{k + 1}"] = P[:, k]
    atomic_write(root / POINTS, lambda tmp: points.to_parquet(tmp, index=False))
    total = float(sum(pca["explained_variance_ratio"]))
    metrics = {
        "shots": int(len(Z)),
        "z_columns": list(Z_COLUMNS),
        **pca,
        "explained_variance_total": total,
        "above_threshold": total > p.threshold,
        "threshold": p.threshold,
        "standardise": p.standardise,
    }
    write_json(root / DETAILS, metrics)
    write_metrics(root / METRICS, headline(metrics))
    return metrics


def headline(details: dict) -> dict:
    """What ``dvc exp show`` compares: the share of z's variance the components explain."""
    return {"pca_explained_variance": details["explained_variance_total"]}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m stages.pca [--params FILE] [--root DIR]``."""
    keys = ("shots", "explained_variance_ratio", "explained_variance_total")
    return stage_main(
        "pca",
        __doc__,
        argv,
        lambda a: run(load_section(a.params, "pca", PCAParams), a.root),
        lambda m: print(json.dumps({k: m[k] for k in keys}, indent=1)),
    )


if __name__ == "__main__":
    sys.exit(main())
