"""Principal components of the shot states z (thesis 5.3.1): the plane the thesis draws
data and models in. A fitted PCA is a plain dict (JSON-ready): mean, scale, components,
explained variance ratios."""

from __future__ import annotations

import numpy as np


def fit_pca(Z: np.ndarray, components: int, standardise: bool) -> dict:
    """Mean, scale, components (rows) and explained variance ratios of z, by SVD."""
    if len(Z) < 2:
        raise ValueError(f"PCA needs at least 2 usable shots, got {len(Z)}")
    mean = Z.mean(0)
    scale = Z.std(0) if standardise else np.ones(Z.shape[1])
    scale = np.where(scale > 0, scale, 1.0)
    _, sv, vt = np.linalg.svd((Z - mean) / scale, full_matrices=False)
    var = sv**2
    # Fix each component's sign (largest loading positive) so reruns draw the same picture.
    vt = vt * np.sign(vt[np.arange(len(vt)), np.abs(vt).argmax(1)])[:, None]
    return {
        "mean": mean.tolist(),
        "scale": scale.tolist(),
        "components": vt[:components].tolist(),
        "explained_variance_ratio": (var / var.sum())[:components].tolist(),
    }


def project(pca: dict, Z: np.ndarray) -> np.ndarray:
    """z (N, 4) -> principal coordinates (N, components)."""
    return ((Z - np.array(pca["mean"])) / np.array(pca["scale"])) @ np.array(pca["components"]).T


def unproject(pca: dict, P: np.ndarray) -> np.ndarray:
    """Principal coordinates -> z on the plane of the components (for model surfaces)."""
    return P @ np.array(pca["components"]) * np.array(pca["scale"]) + np.array(pca["mean"])
