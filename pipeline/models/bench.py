"""Benchmarks of the predictors' hot paths (``make bench``; never asserted in a test).

The MPC's sampling solver predicts (beta1, beta0) for N = 20 future states per decision,
and the thesis' budget for a whole decision is one camera frame; the issue asks for a
decision p99 <= 0.2 ms. Each predictor is fitted on synthetic states of the thesis' size
(120 shots) and timed on one state and on a batch of 20.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.models import PREDICTORS, MLPPredictor


def _data(seed: int):
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(120, 4)) * [0.02, 0.02, 0.05, 0.05] + [0.03, 0.01, 0.42, -0.33]
    Y = np.column_stack([np.tanh(30 * Z[:, 0]) + Z[:, 2], Z[:, 1] + 0.1 * Z[:, 2]])
    return Z, Y


def _time(call, repeats: int) -> dict:
    ts = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        call()
        ts[i] = time.perf_counter() - t0
    return {"median_us": float(np.median(ts) * 1e6), "p99_us": float(np.percentile(ts, 99) * 1e6)}


def bench(repeats: int = 2000, seed: int = 0) -> dict:
    """Latency (us, median and p99) of predict on 1 and 20 states for each predictor, and of
    the MLP's ``predict_one``; fitted on 120 synthetic shots (MLP 200 epochs: the weights'
    values do not change the cost)."""
    Z, Y = _data(seed)
    out = {"repeats": repeats}
    for name, cls in PREDICTORS.items():
        model = cls(epochs=200) if cls is MLPPredictor else cls()
        model.fit(Z, Y)
        out[name] = {
            "predict_1": _time(lambda m=model: m.predict(Z[:1]), repeats),
            "predict_20": _time(lambda m=model: m.predict(Z[:20]), repeats),
        }
        if isinstance(model, MLPPredictor):
            out[name]["predict_one"] = _time(lambda m=model: m.predict_one(Z[0]), repeats)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench(), indent=1))
