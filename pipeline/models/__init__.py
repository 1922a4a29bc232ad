"""Trajectory predictors z -> (beta1, beta0) (thesis 5.3-5.4) and their tuning."""

from pipeline.models.base import Predictor, load_predictor
from pipeline.models.mlp import MLPPredictor
from pipeline.models.polynomial import PolynomialPredictor
from pipeline.models.svr import SVRPredictor

# The names the stages, files and reports use for each predictor.
PREDICTORS = {"polynomial": PolynomialPredictor, "svr": SVRPredictor, "mlp": MLPPredictor}

__all__ = [
    "PREDICTORS",
    "MLPPredictor",
    "PolynomialPredictor",
    "Predictor",
    "SVRPredictor",
    "load_predictor",
]
