"""Report section of the closed-loop evaluation (thesis 5.5, Figures 5.16-5.19).

Reads ``datasets/evaluation/shots.parquet`` and ``reports/details/evaluate.json`` (stage
``evaluate``): the hit-rate table beside the thesis' numbers, SAC vs A-SAC errors (5.16),
the error distributions per model x target x start (5.17; 5.18 cradled, 5.19 ramp), hit
rate versus training-set size, the decision-latency histogram and the shot counts.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from pipeline.control.evaluation import OUTLIER_IN
from pipeline.io import read_json, read_parquet
from pipeline.report.html import Section

SHOTS = Path("datasets/evaluation/shots.parquet")
DETAILS = Path("reports/details/evaluate.json")  # the stage's details (stages.evaluate)
# Thesis 5.5.3: the lowest hit rate over the targets of each model, cradled / ramp middle.
THESIS_HIT_RATE = {
    "polynomial": {"cradled": 0.92, "ramp_middle": 0.85},
    "svr": {"cradled": 0.96, "ramp_middle": 0.85},
    "mlp": {"cradled": 0.98, "ramp_middle": 0.96},
}
GOAL = 0.99  # the goal: >= 99% in every target x start cell (MLP + A-SAC)
MODEL_ORDER = ("polynomial", "svr", "mlp", "oracle")


def _pct(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.0f}%"


def hit_rate_rows(m: dict) -> tuple[list[str], list[list]]:
    """Header and rows of the hit-rate table (model x start; targets, lowest, mean |error|,
    thesis, goal)."""
    hr = m["hit_rate"]
    mae = m.get("mean_abs_error_in", {})
    targets = sorted({t for ss in hr.values() for ts in ss.values() for t in ts})
    rows = []
    for model in [k for k in MODEL_ORDER if k in hr] + sorted(set(hr) - set(MODEL_ORDER)):
        for start, ts in hr[model].items():
            vals = [ts.get(t) for t in targets]
            low = min((v for v in vals if v is not None), default=None)
            thesis = THESIS_HIT_RATE.get(model, {}).get(start)
            goal = "" if low is None or model == "oracle" else ("met" if low >= GOAL else "not met")
            e = mae.get(model, {}).get(start)
            rows.append(
                [model, start, *map(_pct, vals), _pct(low), "" if e is None else f"{e:.2f}",
                 f">= {_pct(thesis)}" if thesis else "", goal]
            )  # fmt: skip
    header = [
        "model", "start", *targets, "lowest", "mean |error| in", "thesis (lowest)",
        f"goal {_pct(GOAL)}",
    ]  # fmt: skip
    return header, rows


def _band(ax, tol: float) -> None:
    ax.axhspan(-tol, tol, color="tab:green", alpha=0.12, lw=0)
    ax.axhline(0, color="0.4", lw=0.6)


def _strips(ax, groups: list[tuple[str, np.ndarray]], tol: float) -> None:
    """Box plots with the shots drawn over them, one per group; the hit band +-``tol``."""
    _band(ax, tol)
    data = [g[np.isfinite(g)] for _, g in groups]
    if any(d.size for d in data):
        ax.boxplot([d if d.size else [np.nan] for d in data], widths=0.5, showfliers=False)
    rng = np.random.default_rng(0)  # jitter only, for legibility
    for i, d in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, d.size), np.clip(d, -OUTLIER_IN, OUTLIER_IN),
                ".", ms=3, alpha=0.6)  # fmt: skip
    ax.set_xticks(range(1, len(groups) + 1), [n for n, _ in groups], fontsize=8)


def _grid_figure(df: pd.DataFrame, key: str, order: list[str], title: str, tolerance: dict):
    """One panel per target (columns) x start (rows), one box per value of ``key``; the
    hit band of each target's ``tolerance`` (inches)."""
    targets, starts = sorted(df.target.unique()), sorted(df.start.unique())
    fig, axes = plt.subplots(
        len(starts), len(targets), figsize=(2.6 * len(targets), 2.6 * len(starts)),
        squeeze=False, sharey=True,
    )  # fmt: skip
    for i, start in enumerate(starts):
        for j, target in enumerate(targets):
            cell = df[(df.start == start) & (df.target == target)]
            groups = [(k, cell.loc[cell[key] == k, "error_in"].to_numpy(float)) for k in order]
            ax = axes[i][j]
            _strips(ax, groups, tolerance[target])
            ax.set_title(f"target {target}, {start}", fontsize=9)
            if j == 0:
                ax.set_ylabel("error (in)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def evaluation_section(root: Path) -> Section | None:
    """The evaluation section, or None before the evaluate stage has run."""
    shots_path, metrics_path = root / SHOTS, root / DETAILS
    if not shots_path.is_file() or not metrics_path.is_file():
        return None
    m = read_json(metrics_path, "evaluate stage's details")
    df = read_parquet(shots_path, "evaluated shot table")
    tol = m["tolerance_in"]  # the judging's, from the loop profile
    s = Section("Closed-loop shot aiming (thesis 5.5)")
    s.text(
        "Every shot runs through the rig loop with the simulated camera and actuator: "
        f"perception '{m['params']['perception']}', the ball's Kalman filter, the MPC "
        "(trajectory prediction engine + SAC or A-SAC) and the actuator's 0.5 us tick. The "
        "error is the signed perpendicular distance of the actual launch line (Deming fit of "
        "the tracked launch) from the target centre; a hit is |error| within the target's "
        f"tolerance ({', '.join(f'{t} {v:g} in' for t, v in sorted(tol.items()))}; green "
        "bands). The oracle knows the true state and "
        "times its flip exactly, planned on forks of each shot with the nominal coil: the "
        "floor that no learned controller can beat under the same physics noise."
    )
    if m["hit_rate"]:
        header, rows = hit_rate_rows(m)
        s.table(header, rows, caption="Hit rate per target (trial 'models', A-SAC; oracle)")
    models = df[df.trial.isin(["models", "oracle"])]
    if len(models):
        order = [k for k in MODEL_ORDER if k in set(models.model)]
        s.figure(
            _grid_figure(models, "model", order, "Errors per model, target and start", tol),
            "Figures 5.17-5.19: error distributions of the polynomial, SVR and MLP predictors "
            "with A-SAC (and the oracle), per target and start; errors beyond +-7 in are "
            "drawn at the edge.",
        )
    sva = df[df.trial == "sac_vs_asac"]
    if len(sva):
        mae = m["sac_vs_asac"]["mean_abs_error_in"]
        s.figure(
            _grid_figure(sva, "controller", ["sac", "asac"], "MLP: SAC vs A-SAC", tol),
            "Figure 5.16: errors of the MLP with the synchronous SAC (flips only at frame "
            "edges) and with A-SAC (any 0.5 us tick). Mean |error|: SAC "
            f"{_fmt(mae.get('sac'))} in, A-SAC {_fmt(mae.get('asac'))} in.",
        )
    ts = df[df.trial == "train_size"]
    if len(ts):
        fig, ax = plt.subplots(figsize=(5.5, 3.4))
        for start, g in ts.groupby("start"):
            rate = g.groupby("train_size").hit.mean()
            ax.plot(rate.index, 100 * rate.values, marker="o", label=start)
        overall = ts.groupby("train_size").hit.mean()
        ax.plot(overall.index, 100 * overall.values, "k--", marker="s", label="all")
        ax.set(xlabel="training shots per start condition", ylabel="hit rate (%)", ylim=(0, 102))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        s.figure(
            fig,
            "Hit rate of the MLP with A-SAC versus the number of training shots per start "
            "condition (collect takes 120 of each start by default).",
        )
    lat = df.loc[df.controller != "oracle", "decision_latency_us"].dropna().to_numpy(float)
    lat = lat[lat > 0]
    if len(lat):
        fig, q = latency_figure(lat)
        p = m["decision_latency_us"]
        s.figure(
            fig,
            f"Latency of the {len(lat)} firing decisions (controller only), on a log axis: "
            f"p50 {_fmt(q['p50'])} us, p99 {_fmt(q['p99'])} us, max {_fmt(q['max'])} us "
            f"(dashed). Over every computed decision, fired or not: p50 {_fmt(p['p50'])} us, "
            f"p99 {_fmt(p['p99'])} us, max {_fmt(p.get('max'))} us. The thesis' MLP with the "
            "sampling solver needed ~14 ms.",
        )
    rows = [
        [t, c["shots"], c["fired"], c["judged"], c["hits"], c["sim_hits"], c["outliers"],
         ", ".join(f"{k}: {v}" for k, v in c["flags"].items())]
        for t, c in m["counts"].items()
    ]  # fmt: skip
    s.table(
        ["trial", "shots", "fired", "judged", "hits", "sim hits", f"|error| > {OUTLIER_IN:g} in",
         "flags"],
        rows,
        caption="Shots per trial; sim hits = the simulator recorded the target struck. Shots "
        "beyond 7 in are kept and counted (the thesis retook 9 of 720).",
    )  # fmt: skip
    return s


def latency_figure(lat_us: np.ndarray):
    """Histogram of decision latencies (us, > 0) on log-spaced bins and a log axis, p50 and
    p99 marked; returns the figure and the percentiles drawn."""
    q = {"p50": float(np.percentile(lat_us, 50)), "p99": float(np.percentile(lat_us, 99)),
         "max": float(lat_us.max())}  # fmt: skip
    lo, hi = float(lat_us.min()), float(lat_us.max())
    bins = np.geomspace(lo / 1.05, hi * 1.05, 40) if hi > lo else np.array([lo * 0.9, lo * 1.1])
    fig, ax = plt.subplots(figsize=(6.5, 3.2), layout="constrained")
    ax.hist(lat_us, bins=bins, color="tab:blue")
    ax.set_xscale("log")
    for key, colour in (("p50", "k"), ("p99", "tab:red")):
        ax.axvline(q[key], color=colour, ls="--", lw=1, label=f"{key} {q[key]:.0f} us")
    ax.set(xlabel="decision latency (us, log scale)", ylabel="firing decisions")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig, q


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"
