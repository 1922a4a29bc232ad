"""The neural predictor of thesis 5.3: one small two-hidden-layer net per output (torch, CPU).

The thesis' tuned nets: 16 tanh units, then 128 ReLU units; dropout 20% for f_beta1 and 0%
for f_beta0. Each net is trained full-batch with Adam on standardised inputs and targets
(about a hundred shots fit in one batch); ``curves_`` records the training and validation
loss per epoch (Figure 5.11).

Predicting does not go through torch: after fitting, the standardisation is folded into the
first and last layers and the two nets are stacked block-diagonally into numpy arrays,
so a decision on both outputs is three small matrix products (``predict``; ``predict_one``
for a single state). Dropout is off at prediction, as in torch's eval mode.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
from torch import nn

from pipeline.models.base import Predictor, check_targets, check_z

ACTIVATIONS = ("tanh", "relu", "sigmoid", "elu")
_TORCH_ACT = {"tanh": nn.Tanh, "relu": nn.ReLU, "sigmoid": nn.Sigmoid, "elu": nn.ELU}


def _np_act(name: str, a: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(a, out=a)
    if name == "relu":
        return np.maximum(a, 0.0, out=a)
    if name == "sigmoid":
        return 0.5 * (1.0 + np.tanh(0.5 * a))  # = 1 / (1 + e^-a), without overflow
    return np.where(a > 0, a, np.expm1(np.minimum(a, 0.0)))  # elu, alpha 1


class _Dropout(nn.Module):
    """Dropout drawing its masks from its own generator: parallel trials in threads share
    torch's global RNG, so masks from it would depend on the other threads."""

    def __init__(self, rate: float, generator: torch.Generator):
        super().__init__()
        self.rate, self.generator = rate, generator

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        if not self.training or self.rate == 0.0:
            return a
        keep = torch.rand(a.shape, generator=self.generator, dtype=a.dtype) >= self.rate
        return a * keep / (1.0 - self.rate)


def _net(hidden, activations, dropout: float, generator: torch.Generator) -> nn.Sequential:
    """4 -> hidden[0] -> hidden[1] -> 1, float64, initialised from ``generator`` (torch's
    default Linear initialisation, drawn from our generator instead of the global one)."""
    layers, n_in = [], 4
    for h, act in zip(hidden, activations, strict=True):
        layers += [nn.Linear(n_in, h), _TORCH_ACT[act](), _Dropout(dropout, generator)]
        n_in = h
    layers.append(nn.Linear(n_in, 1))
    net = nn.Sequential(*layers).double()
    with torch.no_grad():
        for m in net:
            if isinstance(m, nn.Linear):
                bound = 1.0 / math.sqrt(m.in_features)
                m.weight.uniform_(-bound, bound, generator=generator)
                m.bias.uniform_(-bound, bound, generator=generator)
    return net


class MLPPredictor(Predictor):
    """Two torch MLPs, one for beta1 and one for beta0, with their own dropout rates.

    ``hidden`` and ``activations`` are shared by the two nets (two layers each);
    ``dropout`` is (beta1 net, beta0 net). ``fit(Z, Y, Z_val, Y_val)`` records validation
    loss too when given a validation set, and then (``restore_best``) keeps each net's weights
    of its lowest validation loss. Same ``seed``, same data: same weights.
    """

    _state_names = ("layers_", "curves_")

    def __init__(
        self,
        hidden: tuple[int, int] = (16, 128),
        activations: tuple[str, str] = ("tanh", "relu"),
        dropout: tuple[float, float] = (0.2, 0.0),
        lr: float = 0.01,
        epochs: int = 1500,
        weight_decay: float = 1e-5,
        seed: int = 0,
        restore_best: bool = True,
    ):
        self.hidden = hidden
        self.activations = activations
        self.dropout = dropout
        self.lr = lr
        self.epochs = epochs
        self.weight_decay = weight_decay
        self.seed = seed
        self.restore_best = restore_best

    def _validate(self) -> None:
        hidden, acts, drop = tuple(self.hidden), tuple(self.activations), tuple(self.dropout)
        if len(hidden) != 2 or not all(int(h) == h and h >= 1 for h in hidden):
            raise ValueError(f"hidden must be two positive layer sizes, got {self.hidden!r}")
        if len(acts) != 2 or not all(a in ACTIVATIONS for a in acts):
            raise ValueError(f"activations must be two of {ACTIVATIONS}, got {self.activations!r}")
        if len(drop) != 2 or not all(0.0 <= d < 1.0 for d in drop):
            raise ValueError(
                f"dropout must be two rates in [0, 1) for (beta1, beta0), got {self.dropout!r}"
            )
        if not (self.lr > 0 and int(self.epochs) >= 1 and self.weight_decay >= 0):
            raise ValueError("lr must be > 0, epochs >= 1 and weight_decay >= 0")

    def fit(self, Z, Y, Z_val=None, Y_val=None):
        self._validate()
        Z = check_z(Z)
        Y = check_targets(Y, len(Z))
        val = None
        if Z_val is not None:
            Zv = check_z(Z_val, "Z_val")
            val = (Zv, check_targets(Y_val, len(Zv)))
        z_mean, z_sd = Z.mean(0), _sd(Z)
        y_mean, y_sd = Y.mean(0), _sd(Y)
        zt = torch.from_numpy((Z - z_mean) / z_sd)
        zv = torch.from_numpy((val[0] - z_mean) / z_sd) if val else None
        folded, self.curves_ = [], {}
        self.best_epochs_: dict[str, int | None] = {}  # restore_best's epochs (not saved)
        for j, name in enumerate(("beta1", "beta0")):
            yt = torch.from_numpy((Y[:, j : j + 1] - y_mean[j]) / y_sd[j])
            yv = torch.from_numpy((val[1][:, j : j + 1] - y_mean[j]) / y_sd[j]) if val else None
            # Weights and dropout masks come from a generator of our own: same seed, same
            # net, whatever other threads (parallel tuning trials) draw meanwhile.
            gen = torch.Generator().manual_seed(int(self.seed) * 2 + j)
            net = _net(self.hidden, self.activations, float(self.dropout[j]), gen)
            with _one_thread():
                curve = _train(
                    net, zt, yt, zv, yv, self.lr, int(self.epochs), self.weight_decay,
                    bool(self.restore_best),
                )  # fmt: skip
            self.best_epochs_[name] = curve.pop("best_epoch", None)
            self.curves_[name] = {k: (v * y_sd[j] ** 2).tolist() for k, v in curve.items()}
            folded.append(_fold(net, z_mean, z_sd, y_mean[j], y_sd[j]))
        self.layers_ = _block_diagonal(*folded)
        return self

    def predict(self, Z) -> np.ndarray:
        self._check_fitted()
        return self._forward(check_z(Z))

    def predict_one(self, z) -> tuple[float, float]:
        """(beta1, beta0) of one state z = (x, y, xdot, ydot), without input checks."""
        out = self._forward(np.asarray(z, float)[None, :])
        return float(out[0, 0]), float(out[0, 1])

    def _forward(self, a: np.ndarray) -> np.ndarray:
        (w1, b1), (w2, b2), (w3, b3) = self.layers_
        a = _np_act(self.activations[0], a @ w1 + b1)
        a = _np_act(self.activations[1], a @ w2 + b2)
        return a @ w3 + b3


@contextlib.contextmanager
def _one_thread():
    """Train on one intra-op thread: these nets are too small to gain from more, and on a
    busy 2-core machine extra threads only contend (measured: 0.8 s vs 1.7 s for a fit)."""
    before = torch.get_num_threads()
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def _sd(A: np.ndarray) -> np.ndarray:
    sd = A.std(axis=0)
    return np.where(sd > 0, sd, 1.0)


def _train(
    net, zt, yt, zv, yv, lr: float, epochs: int, weight_decay: float, restore_best: bool = False
) -> dict:
    """Full-batch Adam on the MSE; per-epoch losses in standardised units. With a validation
    set and ``restore_best``, the net ends with the weights of its best validation epoch
    (early stopping without stopping: the curve stays whole for Figure 5.11)."""
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    loss_fn = nn.MSELoss()
    train, valid = np.empty(epochs), np.empty(epochs) if zv is not None else None
    best, best_state, best_epoch = math.inf, None, None
    for e in range(epochs):
        net.train()
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(net(zt), yt)
        loss.backward()
        opt.step()
        train[e] = loss.item()
        if zv is not None:
            net.eval()
            with torch.no_grad():
                valid[e] = loss_fn(net(zv), yv).item()
            if restore_best and valid[e] < best:
                best, best_epoch = valid[e], e
                best_state = {k: v.clone() for k, v in net.state_dict().items()}
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    out = {"train": train}
    if best_epoch is not None:
        out["best_epoch"] = best_epoch
    if valid is not None:
        out["validation"] = valid
    return out


def _fold(net: nn.Sequential, z_mean, z_sd, y_mean: float, y_sd: float) -> list:
    """The net's linear layers as numpy (W, b), with the input standardisation folded into
    the first layer and the output's into the last: predict then works on raw z."""
    lin = [m for m in net if isinstance(m, nn.Linear)]
    ws = [m.weight.detach().numpy().T.copy() for m in lin]  # (in, out)
    bs = [m.bias.detach().numpy().copy() for m in lin]
    # ((z - mean) / sd) @ W + b  ==  z @ (W / sd[:, None]) + (b - (mean / sd) @ W)
    bs[0] = bs[0] - (z_mean / z_sd) @ ws[0]
    ws[0] = ws[0] / z_sd[:, None]
    ws[-1], bs[-1] = ws[-1] * y_sd, bs[-1] * y_sd + y_mean
    return [(w, b) for w, b in zip(ws, bs, strict=True)]


def _block_diagonal(beta1: list, beta0: list) -> list:
    """The two nets as one: layer by layer side by side (first layer), block-diagonal
    (hidden) and into two output columns, so one chain of products predicts both outputs."""
    out = []
    for k, ((wa, ba), (wb, bb)) in enumerate(zip(beta1, beta0, strict=True)):
        if k == 0:
            w = np.hstack([wa, wb])
        else:
            w = np.zeros((wa.shape[0] + wb.shape[0], wa.shape[1] + wb.shape[1]))
            w[: wa.shape[0], : wa.shape[1]] = wa
            w[wa.shape[0] :, wa.shape[1] :] = wb
        out.append((np.ascontiguousarray(w), np.concatenate([ba, bb])))
    return out


__all__ = ["ACTIVATIONS", "MLPPredictor"]
