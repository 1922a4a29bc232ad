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

from pipeline.io import read_json
from pipeline.report.html import Section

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


def _curves(ax, runs, key: str, label: str, floor: float | None = None) -> list[float]:
    """Save-point curves of ``key``, one per run group; returns every value drawn."""
    drawn: list[float] = []
    for i, (name, group) in enumerate(run_groups(runs).items()):
        series = [{r["samples"]: r[key] for r in run["history"] if r.get(key) is not None}
                  for run in group]  # fmt: skip
        xs = sorted(set().union(*series))
        if not xs:
            continue
        mean, lo, hi = _mean_range([[s.get(x, np.nan) for x in xs] for s in series])
        ax.plot(xs, mean, marker="o", ms=3, color=f"C{i}", label=_label(name, len(group)))
        if len(group) > 1:
            ax.fill_between(xs, lo, hi, color=f"C{i}", alpha=0.2, lw=0)
        drawn += [v for s in series for v in s.values()]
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
    """Training-episode return, greedy return and greedy target hits vs training samples."""
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(10.8, 3.4), layout="constrained")
    _episode_curves(a, runs)
    a.set_title("training episodes (epsilon-greedy)", fontsize=9)
    _curves(b, runs, "eval_mean_return", "greedy return per game")
    b.set_title("greedy agent at the save points", fontsize=9)
    _curves(c, runs, "eval_hit_rate", "target hits per game", floor=0.0)
    c.set_title("greedy agent at the save points", fontsize=9)
    handles = {}
    for ax in (a, b, c):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    a.legend(handles.values(), handles.keys(), fontsize=7)
    fig.suptitle(title)
    return fig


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


def rl_section(root: Path) -> Section | None:
    """Learning curves and final scores of every RL experiment that has results."""
    image, feats, modular, peer = (_load(root, n) for n in ("image", "features", "modular",
                                                            "peer"))  # fmt: skip
    if not any((image, feats, modular, peer)):
        return None
    s = Section("Model-free learning (thesis chapter 3)")
    budget = next(r for r in (image, feats, modular, peer) if r)["params"]["budget"]
    s.text(
        f"DQN agents trained with the '{budget}' budget of params.yaml (rl.budget). Each point "
        "is a save point: the greedy agent evaluated on the same seeded games every time. "
        "Rewards of Table 3.2 (swing -0.9, flipper hits the ball +1, target +10) and 3.5."
    )
    rows = []
    for res in (image, feats, modular, peer):
        for run in (res or {}).get("runs", []):
            last = run["history"][-1]
            rows.append([run["name"], run["samples"], last.get("eval_mean_return"),
                         last.get("eval_hit_rate"), last.get("eval_mean_flips"),
                         run["samples_per_s"]])  # fmt: skip
    s.table(["run", "samples", "final return", "hits/game", "flips/game", "samples/s"], rows,
            caption="Final save point of every run")  # fmt: skip
    if image:
        s.figure(
            _curve_figure(image["runs"], "Image-based DQN (cf. Figure 3.3)"),
            "Image DQN: the return of each training episode (dots; line: mean per bin of "
            "samples), and the greedy agent's return and target hits per evaluation game at "
            "each save point." + _moves(image["runs"]),
        )
    if feats:
        s.figure(_curve_figure(feats["runs"], "Motion-feature DQN, three incentives "
                               "(cf. Figure 3.4)"),
                 "Feature DQN with the original, field-based (eq 3.7) and horizontal-line "
                 "(eq 3.8) incentives; panels as above (the incentives add to the training "
                 "return)." + _moves(feats["runs"]))  # fmt: skip
    if image and feats:
        img = image["runs"][0]
        level = img["history"][-1]["eval_hit_rate"]
        base = next(r for r in feats["runs"] if r["name"] == "features_none")
        reach = samples_to_reach(base["history"], level)
        if not level:
            s.text(
                "Finding of section 3.5 (the feature agent reaches the image agent's final "
                "target-hit rate with a quarter of its samples): not measurable at this "
                f"budget, since the image agent hit the target in none of its evaluation games "
                f"after {img['samples']:,} samples. Run rl.budget: thesis to compare."
            )
        else:
            ratio = reach / img["samples"] if reach else math.nan
            s.text(
                f"Finding of section 3.5: the image agent ends at {level:.2f} target hits per "
                f"game after {img['samples']:,} samples; the feature agent (no incentive) "
                + (
                    f"reaches that after {reach:,} samples, {ratio:.2f} of the image agent's "
                    "(thesis: 1/4)."
                    if reach
                    else "reaches it at none of its save points."
                )
            )
    if modular:
        s.figure(
            _curve_figure(
                modular["runs"], "Cradle, shoot-from-cradle and direct agents (cf. Figures 3.5-3.7)"
            ),
            "The modular scheme's two agents and the direct agent, each on its own task "
            "(its own rewards, so the returns differ in scale); panels as above."
            + _moves(modular["runs"]),
        )
        every = modular["long_games"]
        lg = [g for g in every if not g["epsilon"]]  # greedy
        explored = [g for g in every if g["epsilon"]]
        if lg:
            fig, ax = plt.subplots(figsize=(6.5, 3.4), layout="constrained")
            for games, style, tag in ((lg, "-", ""), (explored, "--", " (epsilon)")):
                if games:
                    xs = [g["samples"] for g in games]
                    for scheme, marker, colour in (("modular", "o", "C0"), ("direct", "s", "C1")):
                        ax.plot(xs, [g[scheme]["score"] for g in games], style, marker=marker,
                                color=colour, label=scheme + tag)  # fmt: skip
            ax.set(xlabel="training samples of each agent",
                   ylabel=f"score in {modular['long_game_s']:.0f} s (10 per hit)",
                   title="Modular vs direct (cf. Figure 3.8)")  # fmt: skip
            ax.grid(alpha=0.3)
            ax.legend()
            s.figure(
                fig,
                "Long games with random targets: the rule-based modular combination "
                "against the direct agent, at save points of their training; greedy (solid) "
                "and with a random action at each decision with probability epsilon "
                "(dashed, rl.long_game_epsilon).",
            )
            s.table(
                ["samples", "epsilon", "modular score", "modular drains", "switches",
                 "modular held s", "shoot agent s", "direct score", "direct drains",
                 "direct held s"],
                [[g["samples"], g["epsilon"], g["modular"]["score"],
                  g["modular"]["drains"], g["modular"]["switches"],
                  f"{g['modular']['held_s']:.0f}", f"{g['modular']['shoot_s']:.0f}",
                  g["direct"]["score"], g["direct"]["drains"], f"{g['direct']['held_s']:.0f}"]
                 for g in every],
                caption=f"Long games of {modular['long_game_s']:.0f} s: score (10 per hit), "
                "balls drained (a new one is dropped at once), seconds the ball lay still on a "
                "raised bat (held, not played) and seconds the shoot agent was in control",
            )  # fmt: skip
            first = lg[0]
            hz = modular["params"].get("modular_decision_hz", modular["params"]["decision_hz"])
            told = modular["params"]["modular_target_obs"]
            sees = " and see the wanted target's centre (rl.modular_target_obs)" if told else ""
            s.text(
                f"Section 3.6's agents decide {hz:g} times a second (rl.modular_decision_hz)"
                f"{sees}. "
                f"At the first compared save point ({first['samples']:,} samples) the modular "
                f"scheme scored {first['modular']['score']} and drained "
                f"{first['modular']['drains']} balls, the direct agent "
                f"{first['direct']['score']} and {first['direct']['drains']} (thesis: modular "
                "ahead early)."
                + "".join(
                    f" With epsilon {g['epsilon']:g}: modular {g['modular']['score']}, direct "
                    f"{g['direct']['score']}."
                    for g in explored[:1]
                )
            )
            last = lg[-1]
            s.text(
                f"At the last save point ({last['samples']:,} samples) the ball lay still on a "
                f"raised bat for {last['modular']['held_s']:.0f} of the modular game's "
                f"{modular['long_game_s']:.0f} s (the shoot agent in control for "
                f"{last['modular']['shoot_s']:.0f} s) and for {last['direct']['held_s']:.0f} s "
                "of the direct agent's. A still ball on a raised bat is the same state at "
                "every decision, so a greedy agent that holds it once holds it for ever: "
                "holding costs nothing in Table 3.2, and waiting one decision loses only "
                "1 - gamma of the value, less than the network's error."
            )
    if peer:
        fig = _curve_figure(peer["runs"], "Ours vs Stable-Baselines3 DQN")
        s.figure(fig, "Same env, budget, seeds and evaluation games; SB3 keeps no per-episode "
                 "log here, so the training-episode panel is ours only."
                 + _moves(peer["runs"]))  # fmt: skip
        sm = peer["summary"]
        s.table(
            ["agent", "samples/s", "final return", "mean return over save points"],
            [
                [
                    k,
                    v["samples_per_s"],
                    v["final_eval_mean_return"],
                    v["mean_eval_return_over_save_points"],
                ]
                for k, v in sm.items()
                if isinstance(v, dict)
            ],  # fmt: skip
            caption="Peer comparison; speed ratio ours/SB3 = "
            f"{sm['speed_ratio_ours_over_sb3']:.2f}",
        )
    return s
