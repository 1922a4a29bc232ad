"""Report section of the model-free experiments (thesis chapter 3, Figures 3.3 to 3.8).

Each experiment's curves are three panels: the return of the training episodes (the
epsilon-greedy agent as it learns; at the small budget this is what moves), and the greedy
agent's return and target hits at each save point. Runs that differ only by seed (a
``_seed<N>`` name suffix, or the same name more than once) are drawn as their mean with the
range over the seeds shaded.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import EngFormatter

from pipeline.io import read_json
from pipeline.report.html import Section
from pipeline.rl.campaign import OUT, load_results
from pipeline.rl.findings import (
    MIN_SEEDS,
    PEER_HEADER,
    TABLE_HEADER,
    flatten,
    mean_sd,
    peer_rows,
    peer_summary,
    table_rows,
)

RESULTS = Path("datasets/rl")


def _load(root: Path, name: str) -> dict | None:
    path = root / RESULTS / name / "results.json"
    return read_json(path) if path.is_file() else None


SEED_SUFFIX = re.compile(r"[_-]seed[_-]?\d+$")


def run_groups(runs) -> dict[str, list[dict]]:
    """The runs by what they are, seeds pooled: name without its ``_seed<N>`` suffix."""
    groups: dict[str, list[dict]] = {}
    for run in runs:
        groups.setdefault(SEED_SUFFIX.sub("", run["name"]), []).append(run)
    return groups


def _mean_range(rows: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column mean, min and max of ``rows`` ignoring NaN (NaN where a column has none)."""
    y = np.ma.masked_invalid(np.asarray(rows, float))
    return tuple(a.filled(np.nan) for a in (y.mean(axis=0), y.min(axis=0), y.max(axis=0)))


def _label(name: str, seeds: int) -> str:
    return name if seeds == 1 else f"{name} (mean, range of {seeds} seeds)"


def _curves(ax, runs, key: str, label: str, floor: float | None = None, style: str = "-",
            legend: bool = True, axes: bool = True) -> list[float]:  # fmt: skip
    """Save-point curves of ``key``, one per run group; returns every value drawn. ``axes``
    False leaves the labels and the y range to the caller (two keys on one panel)."""
    drawn: list[float] = []
    for i, (name, group) in enumerate(run_groups(runs).items()):
        series = [{r["samples"]: r[key] for r in run["history"] if r.get(key) is not None}
                  for run in group]  # fmt: skip
        xs = sorted(set().union(*series))
        if not xs:
            continue
        mean, lo, hi = _mean_range([[s.get(x, np.nan) for x in xs] for s in series])
        ax.plot(xs, mean, style, marker="o", ms=3, color=f"C{i}",
                label=_label(name, len(group)) if legend else None)  # fmt: skip
        if len(group) > 1:
            ax.fill_between(xs, lo, hi, color=f"C{i}", alpha=0.2, lw=0)
        drawn += [v for s in series for v in s.values()]
    if axes:
        _axes(ax, label, drawn, floor)
    return drawn


def _episode_curves(ax, runs) -> list[float]:
    """Return of every training episode against the samples at its end (dots, one seed),
    and its mean per bin of samples (line; mean and range over seeds where several)."""
    drawn: list[float] = []
    for i, (name, group) in enumerate(run_groups(runs).items()):
        eps = [run.get("episodes") or [] for run in group]
        if not any(eps):
            continue
        n = max(len(e) for e in eps)
        top = max(e["samples"] for ep in eps for e in ep)
        edges = np.linspace(0, top, min(20, max(3, n // 3)) + 1)
        rows = []
        for ep in eps:
            x = np.array([e["samples"] for e in ep], float)
            y = np.array([e["return"] for e in ep], float)
            k = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
            rows.append([y[k == b].mean() if (k == b).any() else np.nan
                         for b in range(len(edges) - 1)])  # fmt: skip
            if len(group) == 1:
                ax.scatter(x, y, s=5, color=f"C{i}", alpha=0.3, lw=0)
            drawn += list(y)
        mean, lo, hi = _mean_range(rows)
        mid = (edges[:-1] + edges[1:]) / 2
        ok = np.isfinite(mean)
        ax.plot(mid[ok], mean[ok], color=f"C{i}", lw=1.6, label=_label(name, len(group)))
        if len(group) > 1:
            ax.fill_between(mid[ok], lo[ok], hi[ok], color=f"C{i}", alpha=0.2, lw=0)
    _axes(ax, "training-episode return", drawn, None)
    return drawn


def _axes(ax, label: str, values: list[float], floor: float | None) -> None:
    """Labels, grid and a y range that does not invent negative hits or hide a flat line."""
    ax.set(xlabel="training samples", ylabel=label)
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 100k, 200k: readable at 5e5
    ax.grid(alpha=0.3)
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not v.size:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", color="0.4")
        return
    lo, hi = float(v.min()), float(v.max())
    if hi == lo:
        ax.text(0.5, 0.55, f"{lo:g} at every save point", transform=ax.transAxes,
                ha="center", color="0.35", fontsize=9)  # fmt: skip
        half = max(1.0, abs(lo) * 0.5) if floor is None else 1.0
        lo, hi = (lo - half, hi + half) if floor is None else (floor, max(hi, floor) + half)
        ax.set_ylim(lo, hi)
    elif floor is not None:
        ax.set_ylim(bottom=floor)


def _curve_figure(runs, title: str):
    """Training return, the headline (epsilon) evaluation return, and target hits per game
    (epsilon solid, greedy dashed) vs training samples; seeds as a mean and a band."""
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(10.8, 3.4), layout="constrained")
    if any(run.get("episodes") for run in runs):
        _episode_curves(a, runs)
    else:  # the thesis-budget files keep the save points' mean training return only
        _curves(a, runs, "train_mean_return", "training-episode return")
    a.set_title("training episodes (epsilon-greedy)", fontsize=9)
    key = "eval_eps_mean_return" if _has(runs, "eval_eps_mean_return") else "eval_mean_return"
    _curves(b, runs, key, "return per evaluation game")
    b.set_title("evaluation, epsilon" if "eps" in key else "evaluation, greedy", fontsize=9)
    if key != "eval_mean_return":
        both = _curves(c, runs, "eval_eps_hit_rate", "", axes=False)
        both += _curves(c, runs, "eval_hit_rate", "", style="--", legend=False, axes=False)
        _axes(c, "target hits per game", both, 0.0)
        c.set_title("evaluation: epsilon (solid), greedy (dashed)", fontsize=9)
    else:
        _curves(c, runs, "eval_hit_rate", "target hits per game", floor=0.0)
        c.set_title("evaluation, greedy", fontsize=9)
    handles = {}
    for ax in (a, b, c):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    a.legend(handles.values(), handles.keys(), fontsize=7)
    fig.suptitle(title)
    return fig


def _has(runs, key: str) -> bool:
    return any(h.get(key) is not None for run in runs for h in run["history"])


def _num(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 10 else f"{v:.1f}"


def _moves(runs) -> str:
    """What the curves show at this budget, for the caption: the training return's first
    and last bin and whether the greedy agents' scores moved at all."""
    parts = []
    for name, group in run_groups(runs).items():
        ends = []  # per seed: the mean return of its first and of its last fifth
        for run in group:
            eps = [e["return"] for e in (run.get("episodes") or [])]
            if len(eps) >= 6:
                k = max(1, len(eps) // 5)
                ends.append((np.mean(eps[:k]), np.mean(eps[-k:])))
        if ends:
            first, last = np.mean(ends, axis=0)
            parts.append(f"{name} {_num(first)} -> {_num(last)}")
    text = ""
    if parts:
        text = (" Mean training-episode return, first to last fifth of the episodes: "
                + ", ".join(parts) + ".")  # fmt: skip
    flat = [r.get("eval_hit_rate") for run in runs for r in run["history"]]
    if flat and all(v in (0, None) for v in flat):
        text += " The greedy agents hit the target in none of their evaluation games."
    return text


def samples_to_reach(history: list[dict], level: float, key: str = "eval_hit_rate") -> int | None:
    """Samples at the first save point whose ``key`` reaches ``level``; None if none does."""
    for r in history:
        if r.get(key) is not None and r[key] >= level:
            return r["samples"]
    return None


def _flat(res: dict | None, setup: str | None = None) -> list[dict]:
    """The runs of a stage's (or the campaign's) jobs, seeds pooled by name; one setup."""
    if not res:
        return []
    return [r for r in flatten(res["jobs"]) if setup is None or r["setup"] == setup]


def _setups(res: dict | None) -> list[str]:
    return list(dict.fromkeys(j["setup"] for j in (res or {}).get("jobs", [])))


SETUP_TITLES = {"thesis": "thesis' setup", "holding": "holding-cost ablation"}


def _setup_title(setup: str, p: dict) -> str:
    if setup == "holding":
        return f"{SETUP_TITLES[setup]} (c = {p['holding_cost']:g} per decision)"
    return SETUP_TITLES.get(setup, setup)


def _long_game_figure(modular: dict):
    """Long-game scores of the modular scheme and the direct agent vs samples, one panel per
    setup: mean over seeds with the range shaded; epsilon solid, greedy dashed."""
    setups = _setups(modular)
    fig, axes = plt.subplots(1, len(setups), figsize=(5.4 * len(setups), 3.4),
                             layout="constrained", squeeze=False)  # fmt: skip
    for ax, setup in zip(axes[0], setups, strict=True):
        jobs = [j for j in modular["jobs"] if j["setup"] == setup]
        drawn = []
        for greedy, style in ((False, "-"), (True, "--")):
            for scheme, colour in (("modular", "C0"), ("direct", "C1")):
                per_seed = [{g["samples"]: g[scheme]["score"] for g in j["long_games"]
                             if bool(g["epsilon"]) != greedy} for j in jobs]  # fmt: skip
                xs = sorted(set().union(*per_seed))
                if not xs:
                    continue
                mean, lo, hi = _mean_range([[d.get(x, np.nan) for x in xs] for d in per_seed])
                tag = "greedy" if greedy else "epsilon"
                ax.plot(xs, mean, style, marker="o", ms=3, color=colour,
                        label=f"{scheme}, {tag}")  # fmt: skip
                if len(jobs) > 1:
                    ax.fill_between(xs, lo, hi, color=colour, alpha=0.15, lw=0)
                drawn += [v for d in per_seed for v in d.values()]
        _axes(ax, f"score in {modular['long_game_s']:.0f} s (10 per hit)", drawn, 0.0)
        ax.set_title(f"{_setup_title(setup, modular['params'])}, {len(jobs)} seeds", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("Modular vs direct (cf. Figure 3.8)")
    return fig


def findings_table(s: Section, rows: list[dict], caption: str) -> None:
    """The findings table: claim, setup, measure, per-seed values, verdicts."""
    s.table(TABLE_HEADER, table_rows(rows), caption=caption)


def _peer_table(s: Section, summary: dict, caption: str) -> None:
    s.table(PEER_HEADER, peer_rows(summary), caption=caption + "; speed ratio ours/SB3 "
            + mean_sd(summary["speed_ratio_ours_over_sb3"]))  # fmt: skip


def _experiments(s: Section, res: dict[str, dict | None], where: str) -> None:
    """Curves of every experiment of ``res`` (seed bands), per setup; the long games; the
    findings; the peer."""
    image, feats, modular, peer = (res.get(k) for k in ("image", "features", "modular", "peer"))
    if image:
        s.figure(_curve_figure(_flat(image), f"Image-based DQN (cf. Figure 3.3), {where}"),
                 "Image DQN: training return, and its return and target hits per evaluation "
                 "game at each save point." + _moves(_flat(image)))  # fmt: skip
    for setup in _setups(feats):
        runs = _flat(feats, setup)
        title = _setup_title(setup, feats["params"])
        s.figure(_curve_figure(runs, f"Motion-feature DQN, three incentives (cf. Figure 3.4): "
                               f"{title}"),
                 f"Feature DQN with the original, field-based (eq 3.7) and horizontal-line "
                 f"(eq 3.8) incentives, {title}, {where}." + _moves(runs))  # fmt: skip
    for setup in _setups(modular):
        runs = _flat(modular, setup)
        title = _setup_title(setup, modular["params"])
        s.figure(_curve_figure(runs, f"Cradle, shoot and direct agents (cf. Figures 3.5-3.7): "
                               f"{title}"),
                 "The modular scheme's two agents and the direct agent, each on its own task "
                 f"(its own rewards, so the returns differ in scale), {title}, {where}."
                 + _moves(runs))  # fmt: skip
    if modular and modular["jobs"][0].get("long_games"):
        s.figure(_long_game_figure(modular),
                 f"Long games of {modular['long_game_s']:.0f} s with random targets and drops: "
                 "the rule-based modular combination against the direct agent, at save points "
                 "of their training, epsilon (the headline, solid) and greedy (dashed), mean "
                 f"over the seeds with their range shaded; {where}.")  # fmt: skip
        held = []
        for j in modular["jobs"]:
            last = [g for g in j["long_games"] if not g["epsilon"]][-1]
            held.append([j["setup"], j["seed"], last["samples"],
                         f"{last['modular']['held_s']:.0f}", f"{last['direct']['held_s']:.0f}",
                         last["modular"]["score"], last["direct"]["score"]])  # fmt: skip
        s.table(["setup", "seed", "samples", "modular held s", "direct held s",
                 "modular score", "direct score"], held,
                caption=f"Greedy long games at the last compared save point: seconds of "
                f"{modular['long_game_s']:.0f} the ball lay still on a raised bat (held, not "
                "played). A greedy agent that holds once holds for ever: the same state at "
                "every decision.")  # fmt: skip
    rows = [r for res_ in (feats, modular) if res_ for r in res_.get("findings", [])]
    if rows:
        findings_table(s, rows, f"Chapter 3's claims over seeds, {where}. A verdict needs "
                       f"every seed to agree and at least {MIN_SEEDS} seeds; epsilon is the "
                       "headline protocol (rl.eval_epsilon), greedy second.")  # fmt: skip
    if peer:
        s.figure(_curve_figure(_flat(peer), f"Ours vs Stable-Baselines3 DQN, {where}"),
                 "Same env, budget, seeds and evaluation games; SB3 is evaluated greedily and "
                 "keeps no per-episode log here." + _moves(_flat(peer)))  # fmt: skip
        _peer_table(s, peer.get("summary") or peer_summary(peer["jobs"]),
                    f"Ours vs SB3 over {len(peer['jobs'])} seeds, mean ± sd")  # fmt: skip


def rl_section(root: Path) -> Section | None:
    """Learning curves, long games and findings of every RL experiment that has results:
    the stages' (``rl.budget``) and, when present, the thesis-budget campaign's."""
    res = {n: _load(root, n) for n in ("image", "features", "modular", "peer")}
    campaign = load_results(root / OUT)
    if not any(res.values()) and not campaign:
        return None
    s = Section("Model-free learning (thesis chapter 3)")
    s.text(
        "DQN agents on the rewards of Table 3.2 (swing -0.9, flipper hits the ball +1, target "
        "+10) and 3.5, each trained once per seed of rl.seeds; curves are the mean over the "
        "seeds with their range shaded. Save points evaluate the agent on the same seeded "
        "games every time, with a random action at each decision with probability "
        "rl.eval_epsilon (the Nature DQN's protocol, the headline) and greedily. Every agent "
        "that can hold a still ball is also trained with a holding cost (rl.holding_cost per "
        "decision while the ball lies still on a raised bat), beside the thesis' setup."
    )
    if campaign:
        made = campaign["made"]
        s.text(f"Thesis budget (make thesis-budget; reports/thesis-budget/): "
               f"{campaign['count']} runs, made at commit(s) {', '.join(made['commits'])} "
               f"with rl params {', '.join(made['digests'])}, finished "
               f"{made['first']} to {made['last']}.")  # fmt: skip
        _experiments(s, campaign["results"], "thesis budget")
    budget = next((r["params"]["budget"] for r in res.values() if r), None)
    if budget:
        s.text(f"The stages' budget, '{budget}' (rl.budget, what make repro runs):")
        _experiments(s, res, f"{budget} budget")
    return s
