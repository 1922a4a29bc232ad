"""Chapter 3 over seeds (issue 22): the holding cost, the epsilon evaluation, the seed band,
the findings table and its verdicts, and the resumable thesis-budget campaign."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rldata import TINY, rl_params

from pipeline.rl.campaign import choose_cost
from pipeline.rl.evaluate import evaluate
from pipeline.rl.findings import MIN_SEEDS, band, findings, verdict
from pipeline.sim.env import PinballEnv

ROOT = Path(__file__).resolve().parents[1]


# -- the holding cost --------------------------------------------------------------------------


def test_the_holding_cost_charges_each_decision_a_still_ball_lies_on_a_raised_bat():
    """Same seed, same actions: the rewards differ by exactly -c where the env says held."""
    plain = PinballEnv(task="shoot_from_cradle", decision_hz=10)
    costly = PinballEnv(task="shoot_from_cradle", decision_hz=10, holding_cost=0.5)
    plain.reset(seed=11)
    costly.reset(seed=11)
    held = 0
    for _ in range(30):  # both bats up: the cradled ball lies still
        _, r0, t0, _, i0 = plain.step(3)
        _, r1, t1, _, i1 = costly.step(3)
        assert i0["held"] == i1["held"] and t0 == t1
        assert r1 == pytest.approx(r0 - 0.5 * i1["held"])
        held += i1["held"]
        if t0:
            break
    assert held >= 10  # it did lie still, and was charged
    _, r0, *_ = plain.step(2)  # bats down: the ball rolls off, no charge
    assert not plain._held


def test_the_holding_cost_is_off_in_the_thesis_setup_and_refuses_nonsense():
    assert PinballEnv().holding_cost == 0.0
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="holding_cost"):
            PinballEnv(holding_cost=bad)


# -- the epsilon evaluation -------------------------------------------------------------------


def test_the_epsilon_evaluation_plays_the_greedy_evaluations_games():
    env = {"obs": "features", "task": "direct", "decision_hz": 10}
    hold = lambda obs: 3  # noqa: E731  (a policy that holds a still ball for ever)
    greedy = evaluate(hold, env, 4, seed=100)
    assert evaluate(hold, env, 4, seed=100, epsilon=0.0) == greedy
    explored = evaluate(hold, env, 4, seed=100, epsilon=0.3)
    assert explored == evaluate(hold, env, 4, seed=100, epsilon=0.3)  # its own stream
    assert explored["mean_flips"] > greedy["mean_flips"]  # random actions drop the bats
    with pytest.raises(ValueError, match="epsilon"):
        evaluate(hold, env, 1, seed=1, epsilon=2.0)


# -- verdicts and the findings table ----------------------------------------------------------


def test_a_verdict_needs_every_seed_and_three_of_them():
    assert MIN_SEEDS == 3
    assert verdict([0.1, 2.0, 0.5]) == "reproduced"
    assert verdict([-0.1, -2.0, -0.5]) == "reversed"
    assert verdict([0.1, -2.0, 0.5]) == "not reproduced"  # one seed disagrees
    assert verdict([0.0, 0.0, 0.0]) == "not reproduced"
    assert verdict([1.0, 2.0]) == "no claim (2 seeds < 3)"
    b = band([1.0, 2.0, 3.0, math.nan])
    assert b["n"] == 3 and b["mean"] == 2.0 and b["min"] == 1.0 and b["max"] == 3.0
    assert b["std"] == pytest.approx(np.std([1, 2, 3]))


def _hist(values, key="eval_eps_hit_rate"):
    return [{"samples": 100 * (i + 1), key: v, "eval_hit_rate": v / 2}
            for i, v in enumerate(values)]  # fmt: skip


def _features_job(seed, none, field, random_hits=0.1, setup="thesis"):
    runs = [{"name": "features_none", "history": _hist(none)},
            {"name": "features_field", "history": _hist(field)},
            {"name": "features_horizontal", "history": _hist(none)}]  # fmt: skip
    return {"experiment": "features", "setup": setup, "seed": seed, "runs": runs,
            "random": {"hit_rate": random_hits}}  # fmt: skip


def _modular_job(seed, modular, direct, setup="thesis"):
    games = []
    for k, (m, d) in enumerate(zip(modular, direct, strict=True)):
        for eps in (0.0, 0.05):
            games.append({"samples": 100 * (k + 1), "epsilon": eps,
                          "modular": {"score": m}, "direct": {"score": d}})  # fmt: skip
    return {"experiment": "modular", "setup": setup, "seed": seed, "runs": [],
            "long_games": games}  # fmt: skip


def test_the_findings_table_measures_each_claim_per_seed():
    jobs = [
        # learns: the last third (1 of 3 points) minus 0.1; field: last half (2 of 3) diff
        _features_job(1, none=[0.0, 0.3, 0.6], field=[0.0, 0.5, 0.8]),
        _features_job(2, none=[0.0, 0.2, 0.4], field=[0.0, 0.1, 0.1]),
        _features_job(3, none=[0.0, 0.0, 0.05], field=[0.0, 0.4, 0.6]),
        # modular leads early (first point), direct gains (first gap minus last gap)
        _modular_job(1, modular=[50, 60], direct=[10, 70]),
        _modular_job(2, modular=[30, 30], direct=[20, 40]),
        _modular_job(3, modular=[40, 20], direct=[0, 30]),
    ]
    rows = {r["claim"]: r for r in findings(jobs)}
    learns = rows["the feature agent learns the task"]["epsilon"]
    assert learns["per_seed"] == pytest.approx([0.5, 0.3, -0.05])
    assert learns["verdict"] == "not reproduced"
    field = rows["the field incentive helps"]["epsilon"]
    assert field["per_seed"] == pytest.approx([0.2, -0.2, 0.475])
    assert field["verdict"] == "not reproduced"
    early = rows["modular leads early"]["epsilon"]
    assert early["per_seed"] == [40, 10, 40] and early["verdict"] == "reproduced"
    assert early["mean"] == pytest.approx(30.0)
    catch = rows["direct catches up"]["epsilon"]
    assert catch["per_seed"] == [40 - (-10), 10 - (-10), 40 - (-10)]
    assert catch["verdict"] == "reproduced"
    # The greedy protocol reads the greedy curves (here half the epsilon ones).
    greedy = rows["the feature agent learns the task"]["greedy"]
    assert greedy["per_seed"] == pytest.approx([0.2, 0.1, -0.075])
    assert {r["setup"] for r in rows.values()} == {"thesis"}


def test_the_sweep_picks_the_smallest_cost_that_stops_the_hold():
    def point(cost, seed, held):
        game = {"seconds": 100.0, "held_s": held, "score": 10}
        return {"cost": cost, "seed": seed, "long_games": {"greedy": game, "epsilon": game}}

    pts = [point(0.0, 1, 90), point(0.0, 2, 70), point(0.1, 1, 20), point(0.1, 2, 10),
           point(0.3, 1, 5), point(0.3, 2, 5), point(1.0, 1, 0), point(1.0, 2, 0)]  # fmt: skip
    doc = choose_cost(pts, max_held_share=0.1)
    assert doc["chosen"] == 0.3
    assert [r["greedy_held_share"] for r in doc["table"]] == [0.8, 0.15, 0.05, 0.0]
    # None low enough: the least holding, and the rule says so.
    doc = choose_cost(pts[:4], max_held_share=0.1)
    assert doc["chosen"] == 0.1 and "none did" in doc["rule"]


def test_the_peer_refuses_an_ours_made_under_another_configuration():
    from pipeline.rl.experiments import RLParams, config, peer_comparison

    p = RLParams.model_validate(TINY)
    other = config(p, p.features, "features", "target", 3, target="A", incentive="field")
    made = {"name": "features_field", "config": other.to_dict(), "samples": 400,
            "history": [{"episodes": 1}]}  # fmt: skip
    with pytest.raises(ValueError, match="another configuration"):
        peer_comparison(p, 3, ours=made)


# -- the stage over seeds: the band is the seeds' ----------------------------------------------


@pytest.mark.slow
def test_the_stage_over_two_seeds_draws_their_mean_and_one_worker_gives_the_same(tmp_path):
    def stage(workers, root):
        params = rl_params(tmp_path, workers=workers)
        cmd = [sys.executable, "-m", "stages.rl_features", "--params", str(params),
               "--root", str(root)]  # fmt: skip
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads((root / "datasets/rl/features/results.json").read_text())

    two = stage(2, tmp_path / "two")
    one = stage(1, tmp_path / "one")
    strip = lambda r: [[h for h in run["history"]] for j in r["jobs"] for run in j["runs"]]  # noqa: E731
    no_wall = lambda rows: [[{k: v for k, v in h.items() if k != "wall_s"} for h in run]  # noqa: E731
                            for run in rows]  # fmt: skip
    assert no_wall(strip(two)) == no_wall(strip(one))  # where a run ran changes nothing
    # The plots file is the mean over the seeds' save points.
    curve = pd.read_csv(tmp_path / "two/reports/plots/rl_features/features_none+holding.csv")
    mine = [j for j in two["jobs"] if j["setup"] == "holding"]
    for key in ("eval_eps_mean_return", "eval_mean_return"):
        want = np.mean([[h[key] for h in j["runs"][0]["history"]] for j in mine], axis=0)
        assert curve[key].to_numpy() == pytest.approx(want)
    details = json.loads((tmp_path / "two/reports/details/rl_features.json").read_text())
    fin = details["agents"]["features_none"]["final_eval_eps_mean_return"]
    finals = [j["runs"][0]["history"][-1]["eval_eps_mean_return"] for j in two["jobs"]
              if j["setup"] == "thesis"]  # fmt: skip
    assert fin["n"] == 2 and fin["mean"] == pytest.approx(np.mean(finals))
    assert fin["min"] == min(finals) and fin["max"] == max(finals)
    rows = details["findings"]
    assert {(r["setup"], r["claim"]) for r in rows} == {
        (s, c) for s in ("thesis", "holding")
        for c in ("the feature agent learns the task", "the field incentive helps")}  # fmt: skip
    assert all(len(r["epsilon"]["per_seed"]) == 2 for r in rows)


# -- the campaign: as a user types it, resumable -----------------------------------------------


def _campaign(*args, cwd=ROOT):
    cmd = [sys.executable, "-m", "pipeline.rl.campaign", *map(str, args)]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_campaign_keeps_what_is_done_and_reruns_only_what_is_not(tmp_path):
    from pipeline.report.rl import rl_section

    params, out = rl_params(tmp_path), tmp_path / "reports/thesis-budget"
    run = ("run", "--params", params, "--out", out, "--budget", "small")
    proc = _campaign(*run)
    assert proc.returncode == 0, proc.stderr[-2000:]
    files = sorted(out.glob("rl_*/*.json"))
    assert len(files) == 4 + 4 + 2  # features, modular: 2 setups x 2 seeds; peer: 2 seeds
    doc = json.loads(files[0].read_text())
    assert {"commit", "params_digest", "rl_params", "job", "finished_utc"} <= set(doc)
    assert all("episodes" not in r for r in doc["runs"])  # small files: no per-episode rows
    stamps = {f: f.stat().st_mtime_ns for f in files}
    # The peer's "ours" is the features' original-incentive agent of its seed: SB3 alone trains.
    peer = json.loads((out / "rl_peer/thesis_seed3.json").read_text())
    feats = json.loads((out / "rl_features/thesis_seed3.json").read_text())
    assert peer["runs"][0]["made_as"] == "features_none"
    assert peer["runs"][0]["history"] == feats["runs"][0]["history"]

    # A damaged file and a missing one are run again; the others are kept as they are.
    damaged, missing = out / "rl_features/thesis_seed4.json", out / "rl_peer/thesis_seed3.json"
    damaged.write_text(damaged.read_text()[:100])
    missing.unlink()
    proc = _campaign(*run)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "8 of 10 runs already in" in proc.stderr
    assert f"{damaged}: not a readable" in proc.stderr
    again = {f: f.stat().st_mtime_ns for f in files}
    assert [f for f in files if again[f] != stamps[f]] == sorted([damaged, missing])
    status = _campaign("status", "--params", params, "--out", out, "--budget", "small")
    assert status.stdout.count(": done") == 10

    # Other params: nothing is kept.
    other = rl_params(tmp_path, incentive_c=2.0)
    proc = _campaign("run", "--params", other, "--out", out, "--budget", "small",
                     "--only", "peer")  # fmt: skip
    assert "0 of 2 runs already in" in proc.stderr and "made under other params" in proc.stderr

    # The findings table as Markdown, for a note or an issue.
    table = _campaign("findings", "--out", out)
    assert table.returncode == 0, table.stderr
    assert "| the feature agent learns the task | thesis |" in table.stdout
    assert "no claim (2 seeds < 3)" in table.stdout and "speed ratio ours/SB3" in table.stdout

    # The report draws the campaign's files, labelled with what made them.
    section = rl_section(tmp_path)
    assert section is not None
    assert any("reports/thesis-budget/" in i and doc["commit"] in i for i in section.items)
