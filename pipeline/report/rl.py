"""Report section of the model-free experiments (thesis chapter 3, Figures 3.3 to 3.8)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib.pyplot as plt

from pipeline.report.html import Section

RESULTS = Path("datasets/rl")


def _load(root: Path, name: str) -> dict | None:
    path = root / RESULTS / name / "results.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _curves(ax, runs, key: str, label: str) -> None:
    for run in runs:
        h = [r for r in run["history"] if r.get(key) is not None]
        ax.plot([r["samples"] for r in h], [r[key] for r in h], marker="o", ms=3,
                label=run["name"])  # fmt: skip
    ax.set(xlabel="training samples", ylabel=label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _curve_figure(runs, title: str):
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.4))
    _curves(a, runs, "eval_mean_return", "greedy return per game")
    _curves(b, runs, "eval_hit_rate", "target hits per game")
    fig.suptitle(title)
    return fig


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
            "Image DQN: return and target hits per evaluation game vs samples.",
        )
    if feats:
        s.figure(_curve_figure(feats["runs"], "Motion-feature DQN, three incentives "
                               "(cf. Figure 3.4)"),
                 "Feature DQN with the original, field-based (eq 3.7) and horizontal-line "
                 "(eq 3.8) incentives.")  # fmt: skip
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
            "The modular scheme's two agents and the direct agent, each on its own task.",
        )
        every = modular["long_games"]
        lg = [g for g in every if not g["epsilon"]]  # greedy
        explored = [g for g in every if g["epsilon"]]
        if lg:
            fig, ax = plt.subplots(figsize=(6, 3.4))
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
        s.figure(fig, "Same env, budget, seeds and evaluation games.")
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
