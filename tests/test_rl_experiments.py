"""The chapter 3 experiments as stages: plumbing with tiny budgets, the modular switch."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rldata import TINY, rl_params

from pipeline.report.rl import rl_section, samples_to_reach
from pipeline.rl.experiments import RLParams, config
from pipeline.rl.modular import ModularController, long_game
from stages import _rl_stage, rl_features, rl_modular


def test_budgets_map_to_the_thesis_presets():
    p = RLParams.model_validate({**TINY, "budget": "thesis"})
    img = config(p, p.image, "pixels", "target", 3)
    feat = config(p, p.features, "features", "target", 3)
    assert img.total_steps == 2_000_000 and img.eval_games == 50 and img.learning_rate == 2.5e-4
    assert feat.total_steps == 500_000 and feat.buffer_size == 50_000
    small = RLParams.model_validate(TINY)
    assert config(small, small.features, "features", "target", 3).total_steps == 400


def test_bad_params_name_the_key(tmp_path):
    path = rl_params(tmp_path, budget="huge")
    with pytest.raises(ValueError, match=r"rl\.budget"):
        _rl_stage.load_params(path)


@pytest.mark.slow
def test_feature_and_modular_stages_write_results_metrics_and_a_report(tmp_path):
    params = rl_params(tmp_path)
    assert rl_features.main(["--params", str(params), "--root", str(tmp_path)]) == 0
    assert rl_modular.main(["--params", str(params), "--root", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "datasets/rl/features/results.json").read_text())
    # Every seed in both setups (the thesis' and the holding-cost ablation), in that order.
    assert [(j["setup"], j["seed"]) for j in res["jobs"]] == [
        ("thesis", 3), ("thesis", 4), ("holding", 3), ("holding", 4)]  # fmt: skip
    for job in res["jobs"]:
        assert [r["name"] for r in job["runs"]] == [
            "features_none", "features_field", "features_horizontal"]  # fmt: skip
        assert all(r["history"][-1]["samples"] >= 400 for r in job["runs"])
        cost = 0.1 if job["setup"] == "holding" else None
        assert all(r["config"]["env_kwargs"].get("holding_cost") == cost for r in job["runs"])
    # Every save point left a verified checkpoint behind.
    where = tmp_path / "datasets/rl/features/checkpoints/thesis_seed3/features_none"
    assert list(where.glob("*.pt"))
    mod = json.loads((tmp_path / "datasets/rl/modular/results.json").read_text())
    for job in mod["jobs"]:
        assert {r["name"] for r in job["runs"]} == {"cradle", "shoot_from_cradle", "direct"}
        assert job["long_games"] and {"modular", "direct"} <= set(job["long_games"][0])
        # Each compared save point played greedily and with the evaluation epsilon.
        assert sorted(g["epsilon"] for g in job["long_games"]) == [0.0, 0.0, 0.05, 0.05]
    metrics = json.loads((tmp_path / "reports/metrics/rl_features.json").read_text())
    assert set(metrics) == {f"features_{i}{s}" for i in ("none", "field", "horizontal")
                            for s in ("", "+holding")}  # fmt: skip
    # Two seeds make a band but no claim.
    assert {r["epsilon"]["verdict"] for r in mod["findings"] + res["findings"]} == {
        "no claim (2 seeds < 3)"}  # fmt: skip
    section = rl_section(tmp_path)
    # Curves per setup of both experiments, the long games' figure.
    assert section is not None and sum("<img" in i for i in section.items) == 5
    assert any("modular leads early" in i for i in section.items)


def test_modular_controller_hands_over_on_cradle_and_back_on_hit_or_fall():
    calls = []
    m = ModularController(lambda o: calls.append("c") or 2, lambda o: calls.append("s") or 0)
    obs = np.zeros(6, np.float32)
    ball = (0.0, 0.02, 0.0, 0.0)
    m.act(obs, {"cradled": False, "ball": ball}, fall_line=0.25)
    m.act(obs, {"cradled": True, "ball": ball}, fall_line=0.25)
    assert m.mode == "shoot" and calls == ["c", "s"]
    m.act(obs, {"ball": (0.0, 0.02, 0.0, -0.05)}, fall_line=0.25)  # rolls down the bat
    assert m.mode == "shoot"  # no shot has gone up and come down yet
    m.act(obs, {"ball": (0.0, 0.5, 0.0, 2.0)}, fall_line=0.25)  # flying up: still shooting
    assert m.mode == "shoot"
    m.act(obs, {"ball": (0.0, 0.2, 0.0, -1.0)}, fall_line=0.25)  # falls back down
    assert m.mode == "cradle"
    m.act(obs, {"cradled": True, "ball": ball}, fall_line=0.25)
    m.act(obs, {"target_hits": 1, "ball": (0.0, 0.6, 0.0, 1.0)}, fall_line=0.25)
    assert m.mode == "cradle" and m.switches == 4


def test_long_game_counts_ten_points_per_hit_and_is_deterministic():
    def always(action):
        return lambda obs: action

    a = long_game(always(0), 5.0, seed=4)
    assert a == long_game(always(0), 5.0, seed=4)
    assert a["score"] == 10 * a["hits"] and a["seconds"] == 5.0


def test_long_game_counts_the_time_the_ball_is_held_on_a_raised_bat():
    def always(action):
        return lambda obs: action

    held = long_game(always(3), 20.0, seed=4, decision_hz=10)  # both bats up throughout
    assert held["held_s"] > 10.0 and held["shoot_s"] == 0.0
    assert long_game(always(2), 20.0, seed=4, decision_hz=10)["held_s"] == 0.0  # both down


def test_long_game_epsilon_lets_a_held_ball_go_and_keeps_the_drops():
    def always(action):
        return lambda obs: action

    greedy = long_game(always(3), 20.0, seed=4, decision_hz=10)
    assert long_game(always(3), 20.0, seed=4, decision_hz=10, epsilon=0.0) == greedy
    explored = long_game(always(3), 20.0, seed=4, decision_hz=10, epsilon=0.3)
    assert explored == long_game(always(3), 20.0, seed=4, decision_hz=10, epsilon=0.3)
    assert explored["held_s"] < greedy["held_s"] - 5.0  # random actions drop the bats
    with pytest.raises(ValueError, match="epsilon"):
        long_game(always(3), 1.0, seed=4, epsilon=1.5)


def test_samples_to_reach():
    h = [{"samples": 100, "eval_hit_rate": 0.1}, {"samples": 200, "eval_hit_rate": 0.5}]
    assert samples_to_reach(h, 0.4) == 200 and samples_to_reach(h, 0.9) is None


def test_section_3_6_runs_decide_at_their_own_rate(monkeypatch):
    from pipeline.rl import experiments

    p = RLParams.model_validate({**TINY, "decision_hz": 50, "modular_decision_hz": 10})
    assert config(p, p.modular, "features", "cradle", 3).env_kwargs["decision_hz"] == 50
    seen = []

    def first_run_only(cfg, *args, **kwargs):
        seen.append(cfg.env_kwargs["decision_hz"])
        raise StopIteration  # the rate is all this test wants of the run

    monkeypatch.setattr(experiments, "_run", first_run_only)
    with pytest.raises(StopIteration):
        experiments.modular_vs_direct(p, 3)
    assert seen == [10]


@pytest.mark.slow
def test_the_cradle_agent_learns_at_ten_decisions_a_second():
    """Cradling holds a flipper 0.2 s: 2 held decisions at 10 Hz, which a small budget
    learns (measured: return 0.8 of 1 at 6000 samples), where at 50 Hz (10 in a row) even
    the thesis' 5e5 samples left the return at 0."""
    from pipeline.rl.dqn import train

    p = RLParams.model_validate(TINY)
    size = p.modular.model_copy(update={"samples": 6000, "save_every": 3000, "eval_games": 10})
    cfg = config(p, size, "features", "cradle", 7, decision_hz=p.modular_decision_hz)
    history = train(cfg).history
    assert history[0]["eval_mean_return"] < 0.3 < history[-1]["eval_mean_return"], history


def test_the_shoot_agents_turn_ends_after_its_training_games_length():
    """A shoot agent that never shoots (it only learned games of 5 s) would hold the ball
    cradled for the rest of a long game; its turn ends as its games did."""
    m = ModularController(lambda o: 2, lambda o: 3, max_shoot_steps=3)
    obs, still = np.zeros(6, np.float32), {"ball": (0.0, 0.02, 0.0, 0.0)}
    m.act(obs, {"cradled": True, **still}, fall_line=0.25)  # the shoot agent's first
    for _ in range(2):
        m.act(obs, still, fall_line=0.25)
        assert m.mode == "shoot"
    m.act(obs, still, fall_line=0.25)  # three decisions were its
    assert m.mode == "cradle" and m.switches == 2
