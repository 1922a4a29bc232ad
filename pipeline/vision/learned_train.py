"""Training the learned ball detector (:mod:`pipeline.vision.learned`) on synthetic triplets.

Readable top to bottom, CleanRL style: one settings object (params.yaml
``learned_tracker``), a batch sampler, a loss, a loop. The network is fully convolutional,
so it trains on small random crops of the downscaled triplets (a ball in most of them,
anywhere in the crop; the rest anywhere, most of them without a ball) and runs on whole
frames: each step costs a fraction of a whole-frame step. Every crop is also flipped,
transposed and played backwards at random (a camera may hang any way round over a table;
a ball rolls either way), and its colour channels scaled a little (white balance).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.vision.learned import (
    HeatmapNet,
    LearnedDetector,
    NetSettings,
    gaussian_heatmap,
    to_input,
)
from pipeline.vision.learned_data import RandomiseSettings, TripletSet


class LearnedTrackerParams(BaseModel):
    """params.yaml ``learned_tracker:`` (the stage ``learned_tracker``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    seed: int = 26
    net: NetSettings = NetSettings()
    randomise: RandomiseSettings = RandomiseSettings()
    sequences: int = Field(200, ge=1)  # training sequences
    per_camera: int = Field(4, ge=1)  # sequences through each randomly drawn camera
    frames_per_sequence: int = Field(10, ge=3)  # consecutive frames: T - 2 triplets each
    held_out_sequences: int = Field(40, ge=1)  # scored side by side, never trained on
    steps: int = Field(2000, ge=1)  # optimiser steps
    batch: int = Field(24, ge=1)
    crop: int = Field(80, ge=16, multiple_of=8)  # training crop (input px, square)
    lr: float = Field(0.003, gt=0)  # AdamW, cosine-decayed to 1/20 over the steps
    weight_decay: float = Field(1e-4, ge=0)
    pos_weight: float = Field(50.0, ge=0)  # loss weight on the ball's heatmap, per unit target
    ball_crop_share: float = Field(0.7, ge=0, le=1)  # crops drawn around a ball
    background_frames: int = Field(20, ge=2)  # the tracker's GMM in the side-by-side score
    # torch threads while training (inference is timed on one). 1: on a shared 2-core
    # machine a second thread waits on a busy core, and a step took 7x as long.
    threads: int = Field(1, ge=1)
    progress: bool = True

    @model_validator(mode="after")
    def _check(self) -> LearnedTrackerParams:
        if self.crop > min(self.net.input_width, self.net.input_height):
            raise ValueError(
                f"crop {self.crop} is larger than the input {self.net.input_width}x"
                f"{self.net.input_height}: give a crop <= {min(self.net.input_size)}"
            )
        return self


def heatmap_loss(logits: torch.Tensor, target: torch.Tensor, pos_weight: float) -> torch.Tensor:
    """Binary cross-entropy against the Gaussian target, each pixel weighted 1 + pos_weight
    x target: the ball covers ~0.1% of a crop, and unweighted the network learns "never".
    The weight is symmetric about the true centre, so it does not move the heatmap's
    centroid."""
    w = 1.0 + pos_weight * target
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    return (w * bce).sum() / w.sum()


class CropSampler:
    """Random training crops of a :class:`TripletSet` with their target heatmaps."""

    def __init__(
        self, data: TripletSet, crop: int, sigma: float, ball_share: float, rng: np.random.Generator
    ):
        self.data, self.crop, self.sigma, self.ball_share, self.rng = (
            data,
            crop,
            sigma,
            ball_share,
            rng,
        )
        s, t = data.frames.shape[:2]
        mid = data.uv[:, 1 : t - 1, 0]  # the middle frames' truth, (S, T - 2)
        self.with_ball = np.flatnonzero(np.isfinite(mid).ravel())

    def batch(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(n, 9, crop, crop) inputs and (n, 1, crop, crop) targets."""
        c, rng = self.crop, self.rng
        h, w = self.data.frames.shape[2:4]
        xs = np.empty((n, 3, c, c, 3), np.uint8)
        ys = np.empty((n, 1, c, c), np.float32)
        gains = rng.uniform(0.85, 1.15, (n, 1, 1, 1, 3)).astype(np.float32)
        for i in range(n):
            ball = len(self.with_ball) > 0 and rng.random() < self.ball_share
            index = (
                int(rng.choice(self.with_ball)) if ball else int(rng.integers(self.data.n_triplets))
            )
            trip, uv = self.data.triplet(index)
            if ball:
                # The ball anywhere in the crop, a little way in from its edges.
                m = 4
                x0 = int(np.clip(math.floor(uv[0]) - rng.integers(m, c - m), 0, w - c))
                y0 = int(np.clip(math.floor(uv[1]) - rng.integers(m, c - m), 0, h - c))
            else:
                x0, y0 = int(rng.integers(0, w - c + 1)), int(rng.integers(0, h - c + 1))
            patch = trip[:, y0 : y0 + c, x0 : x0 + c]
            u, v = float(uv[0]) - x0, float(uv[1]) - y0  # NaN stays NaN: no ball
            if rng.random() < 0.5:
                patch, u = patch[:, :, ::-1], c - 1 - u
            if rng.random() < 0.5:
                patch, v = patch[:, ::-1], c - 1 - v
            if rng.random() < 0.5:
                patch, (u, v) = patch.transpose(0, 2, 1, 3), (v, u)
            if rng.random() < 0.5:
                patch = patch[::-1]  # played backwards: the middle frame stays the middle
            xs[i] = patch
            inside = -0.5 <= u < c - 0.5 and -0.5 <= v < c - 0.5
            ys[i, 0] = gaussian_heatmap((u, v) if inside else None, (c, c), self.sigma)
        xs = np.clip(xs * gains + 0.5, 0, 255).astype(np.uint8)
        return to_input(xs), torch.from_numpy(ys)


def train(
    p: LearnedTrackerParams, data: TripletSet, progress: bool | None = None
) -> tuple[LearnedDetector, dict]:
    """Train a network on ``data`` with ``p``'s seed, steps, batch and rates; returns the
    detector and the training history (loss every 50 steps, wall time)."""
    from tqdm import tqdm

    progress = p.progress if progress is None else progress
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    # Same params, same weights: a fixed thread count fixes the CPU kernels' summation order,
    # and deterministic algorithms refuse any kernel that would not repeat itself.
    torch.set_num_threads(p.threads)
    torch.use_deterministic_algorithms(True)
    try:
        torch.manual_seed(p.seed)
        rng = np.random.default_rng([p.seed, 2])
        net = HeatmapNet(p.net.channels)
        opt = torch.optim.AdamW(net.parameters(), lr=p.lr, weight_decay=p.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, p.steps, eta_min=p.lr / 20)
        sampler = CropSampler(data, p.crop, p.net.sigma_px, p.ball_crop_share, rng)
        net.train()
        losses, curve = [], []
        t0 = time.perf_counter()
        bar = tqdm(range(p.steps), desc="training", unit="step", disable=not progress)
        for step in bar:
            x, y = sampler.batch(p.batch)
            loss = heatmap_loss(net(x), y, p.pos_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
            if (step + 1) % 50 == 0 or step + 1 == p.steps:
                mean = float(np.mean(losses[-50:]))
                curve.append({"step": step + 1, "loss": mean})
                bar.set_postfix(loss=f"{mean:.4f}")
        history = {
            "steps": p.steps,
            "train_s": time.perf_counter() - t0,
            "final_loss": curve[-1]["loss"],
            "curve": curve,
            "triplets": int(data.n_triplets),
            "triplets_with_ball": int(len(sampler.with_ball)),
        }
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
    return LearnedDetector(net.eval(), p.net), history
