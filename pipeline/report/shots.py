"""Report sections of the model-based shot aiming data: PCA views, model surfaces, training.

Thesis Figures 5.10-5.13: the shots in the plane of their first two principal components,
coloured by the launch parameter, with each trained predictor's beta1 drawn as a surface
over that plane; Figure 5.11: the MLP's training and validation loss. Everything is read
from the stage outputs under ``root``; a section is None when its inputs do not exist yet.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from pipeline.io import read_json, read_parquet
from pipeline.models import PREDICTORS, load_predictor
from pipeline.models.pca import unproject
from pipeline.report.html import Section
from pipeline.report.pictures import tuning_figure

PCA_DETAILS = Path("reports/details/pca.json")
PCA_POINTS = Path("datasets/pca/points.parquet")
MODELS = Path("datasets/models")
TRAIN_DETAILS = Path("reports/details/train.json")
TUNE_DETAILS = Path("reports/details/tune.json")
LABEL_DETAILS = Path("reports/details/label.json")
STUDIES = Path("datasets/tune/studies.json")  # stage tune: every study's history
#: The launch parameters' colour-bar labels, with their units (eq 5.5: x = beta1 y + beta0).
UNITS = {"beta1": "beta1 (slope dx/dy, m/m)", "beta0": "beta0 (intercept, m)"}


def _json(path: Path) -> dict | None:
    return read_json(path) if path.is_file() else None


def _scatter(ax, points: pd.DataFrame, column: str):
    sc = ax.scatter(
        points["pc1"],
        points["pc2"],
        c=points[column],
        s=14,
        cmap="viridis",
        edgecolors="k",
        linewidths=0.2,
    )
    ax.set(xlabel="PC1", ylabel="PC2")
    ax.grid(alpha=0.3)
    return sc


def pca_figure(points: pd.DataFrame, pca: dict):
    """Shots in PC1/PC2 coloured by beta1 and by beta0."""
    fig, axes = plt.subplots(1, 2, figsize=(10.8, 4), layout="constrained")
    ratio = pca["explained_variance_ratio"]
    for ax, col in zip(axes, ("beta1", "beta0"), strict=True):
        fig.colorbar(_scatter(ax, points, col), ax=ax, label=UNITS.get(col, col))
        ax.set_title(f"{col} over PC1 ({ratio[0]:.0%}) / PC2 ({ratio[1]:.0%})")
    return fig


def surface_figure(points: pd.DataFrame, pca: dict, models: dict, column: str = "beta1"):
    """Each model's prediction of ``column`` over the PC plane, data points on top."""
    j = 0 if column == "beta1" else 1
    g1 = np.linspace(points["pc1"].min(), points["pc1"].max(), 60)
    g2 = np.linspace(points["pc2"].min(), points["pc2"].max(), 60)
    P1, P2 = np.meshgrid(g1, g2)
    Z = unproject(pca, np.column_stack([P1.ravel(), P2.ravel()]))
    fig, axes = plt.subplots(
        1, len(models), figsize=(min(4.4 * len(models), 10.8), 3.6), squeeze=False,
        layout="constrained",
    )  # fmt: skip
    lo, hi = points[column].min(), points[column].max()
    for ax, (name, model) in zip(axes[0], models.items(), strict=True):
        surf = model.predict(Z)[:, j].reshape(P1.shape)
        cs = ax.contourf(
            P1, P2, surf, levels=np.linspace(lo, hi, 15), cmap="viridis", extend="both"
        )
        ax.scatter(
            points["pc1"],
            points["pc2"],
            c=points[column],
            s=10,
            cmap="viridis",
            vmin=lo,
            vmax=hi,
            edgecolors="w",
            linewidths=0.4,
        )
        ax.set(title=f"{name}: {column}", xlabel="PC1", ylabel="PC2")
    fig.colorbar(cs, ax=axes[0].tolist(), label=UNITS.get(column, column))
    return fig


def curves_figure(curves: dict):
    """MLP training and validation loss per epoch, one panel per output (Figure 5.11)."""
    fig, axes = plt.subplots(1, 2, figsize=(10.8, 3.4), layout="constrained")
    for ax, name in zip(axes, ("beta0", "beta1"), strict=True):
        for part, style in (("train", "-"), ("validation", "--")):
            if part in curves.get(name, {}):
                ax.semilogy(curves[name][part], style, label=part)
        unit = "m^2" if name == "beta0" else "dimensionless"
        ax.set(title=f"f_{name} training", xlabel="epoch", ylabel=f"MSE ({unit})")
        ax.grid(alpha=0.3)
        ax.legend()
    return fig


def pca_section(root: Path) -> Section | None:
    """PCA views, model surfaces, tuning and training results of the shot predictors."""
    root = Path(root)
    pca = _json(root / PCA_DETAILS)
    if pca is None or not (root / PCA_POINTS).is_file():
        return None
    points = read_parquet(root / PCA_POINTS, "PCA points table")
    s = Section("Shot data, PCA and trajectory predictors (thesis 5.1.2-5.4)")
    label = _json(root / LABEL_DETAILS)
    if label:
        s.text(
            f"{label['shots']} shots collected, {label['labelled']} labelled, "
            f"{label['flagged']} flagged and kept out of training: "
            f"{label['flag_reasons'] or 'none'}. Launch lines are Deming fits of the "
            f"launch phase (median {label['launch_points_median']} frames)."
        )
    ratio = pca["explained_variance_ratio"]
    if len(ratio) < 2 or "pc2" not in points:
        s.text(f"PCA kept {len(ratio)} component(s) (pca.components); the PC1/PC2 views need 2.")
        return s
    s.text(
        f"Two principal components of the standardised z_F hold "
        f"{pca['explained_variance_total']:.1%} of its variance (thesis: more than 90%): "
        f"PC1 {ratio[0]:.1%}, PC2 {ratio[1]:.1%}."
    )
    s.figure(
        pca_figure(points, pca),
        "Shots in the PC1/PC2 plane, coloured by the launch parameters (cf. thesis 5.3.1).",
    )
    models = {
        n: load_predictor(root / MODELS / f"{n}.npz")
        for n in PREDICTORS
        if (root / MODELS / f"{n}.npz").is_file()
    }
    if models:
        for col in ("beta1", "beta0"):
            s.figure(
                surface_figure(points, pca, models, col),
                f"Predicted {col} over the PC plane (cf. Figures 5.12, 5.13); points "
                "are the shots.",
            )
    tune = _json(root / TUNE_DETAILS)
    if tune:
        rows = [
            [n, tune[n]["trials"], tune[n]["best_value"], json.dumps(tune[n]["best_params"])]
            for n in ("polynomial", "svr", "mlp")
            if n in tune
        ]
        s.table(
            ["predictor", "trials", "best validation error", "best params"],
            rows,
            caption="Tuning (TPE over a finite space; error = MSE / variance, mean of "
            "beta1 and beta0)",
        )
        studies = _json(root / STUDIES)
        if studies and any(v.get("history") for v in studies.values()):
            s.figure(
                tuning_figure({k: v for k, v in studies.items() if v.get("history")}),
                "Tuning history per predictor (datasets/tune/studies.json): each trial's "
                "validation error in the order TPE proposed it, the best so far (red) and "
                "the best trial (star). Trials more than 10x the median are drawn at the "
                "top edge (grey triangles); a finite space makes TPE repeat points, so "
                "distinct values are counted too.",
            )
        if "best_value_per_kernel" in tune.get("svr", {}):
            kern = tune["svr"]["best_value_per_kernel"]
            s.table(
                ["SVR kernel", "best validation error"],
                [[k, v] for k, v in kern.items()],
                caption="SVR kernels compared (the thesis found polynomial best)",
            )
    train = _json(root / TRAIN_DETAILS)
    if train:
        rows = []
        for n in PREDICTORS:
            if n in train and "validation" in train[n]:
                v = train[n]["validation"]
                rows.append(
                    [
                        n,
                        v["rmse_beta1"],
                        v["rmse_beta0"],
                        v["relative_mse"],
                        100 * v["rmse_x_at_0.42m"],
                    ]
                )
        s.table(
            [
                "predictor",
                "RMSE beta1",
                "RMSE beta0 (m)",
                "MSE / var",
                "RMSE of x at y = 0.42 m (cm)",
            ],
            rows,
            caption=f"Validation scores ({train['train_shots']} training, "
            f"{train['validation_shots']} validation shots)",
        )
    curves = _json(root / MODELS / "curves.json")
    if curves:
        s.figure(
            curves_figure(curves),
            "MLP training and validation loss (cf. Figure 5.11), "
            "in the units of each output squared.",
        )
    return s
