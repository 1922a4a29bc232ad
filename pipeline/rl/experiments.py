"""The model-free experiments of thesis chapter 3, as the ``rl_*`` dvc stages run them.

Each experiment trains one or more DQN agents with :func:`pipeline.rl.dqn.train` and returns
plain records (JSON-ready): the per-save-point history of every run and a summary. The
``budget`` decides the size: ``small`` fits all RL stages in a few minutes of a 2-core CPU
(the default of ``dvc repro``); ``thesis`` is the thesis' own (2e6 image samples, 5e5
feature samples, evaluation on 50 games).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pipeline.rl.config import DQNConfig
from pipeline.rl.dqn import load_q_network, train
from pipeline.rl.evaluate import greedy_policy
from pipeline.rl.modular import ModularController, long_game

INCENTIVES = ("none", "field", "horizontal")


class RunSize(BaseModel):
    """Budget of one kind of run in the ``small`` preset."""

    model_config = ConfigDict(extra="forbid")
    samples: int = Field(gt=0)
    save_every: int = Field(gt=0)
    eval_games: int = Field(ge=1)


class RLParams(BaseModel):
    """``params.yaml``'s ``rl`` section."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 7
    budget: Literal["small", "thesis"] = "small"
    playfield: str = "default"
    decision_hz: float = Field(50.0, gt=0)
    # Section 3.6's agents (cradle, shoot, direct, and their long games) decide at this rate.
    # Cradling needs a flipper held CRADLE_HOLD_S = 0.2 s: 10 held decisions in a row at
    # 50 Hz, which epsilon-greedy exploration never strings together (the thesis budget at
    # 50 Hz: the cradle agent's return was 0 at all 20 save points); at 10 Hz it is 2.
    modular_decision_hz: float = Field(10.0, gt=0)
    # Section 3.6's random target in its agents' observation (two more features, the target's
    # centre; see PinballEnv's target_obs). False: the thesis' six features.
    modular_target_obs: bool = False
    target: str = "A"  # the one scoring target of section 3.3
    incentive_c: float = 1.0  # C of eqs 3.7 and 3.8
    image: RunSize
    features: RunSize
    modular: RunSize
    long_game_s: float = Field(100.0, gt=0)  # small budget; the thesis budget plays 1000 s
    long_game_points: int = Field(4, ge=1)  # save points at which the long games are played
    # Each long game is played greedily and, when > 0, again with this epsilon (the Nature
    # DQN's evaluation): a greedy agent can hold a still ball for ever (modular.long_game).
    long_game_epsilon: float = Field(0.05, ge=0.0, le=1.0)

    @field_validator("playfield")
    @classmethod
    def _playfield_loads(cls, name: str) -> str:
        from pipeline.playfield import load_playfield

        load_playfield(name)  # refused here, not minutes into the first run
        return name

    @model_validator(mode="after")
    def _target_on_the_table(self) -> RLParams:
        from pipeline.playfield import load_playfield

        targets = sorted(load_playfield(self.playfield).targets)
        if self.target not in targets:
            raise ValueError(
                f"rl.target '{self.target}': playfield {self.playfield} has targets {targets}"
            )
        return self


def config(p: RLParams, size: RunSize, obs: str, task: str, **env: Any) -> DQNConfig:
    """The DQN configuration of one run: the budget's preset with this run's env.

    ``env`` may override ``decision_hz`` (default ``p.decision_hz``)."""
    env_kwargs = {"obs": obs, "task": task, "playfield": p.playfield,
                  "decision_hz": p.decision_hz, **env}  # fmt: skip
    if p.budget == "thesis":
        preset = DQNConfig.thesis_image if obs == "pixels" else DQNConfig.thesis_features
        return preset(env_kwargs=env_kwargs, seed=p.seed)
    small = dict(
        total_steps=size.samples,
        save_every=size.save_every,
        eval_games=size.eval_games,
        learning_starts=min(1000, size.samples // 10),
    )
    if obs == "pixels":  # frames are 28 KB a transition: a smaller memory
        small.update(buffer_size=min(10_000, size.samples), train_frequency=4)
    return DQNConfig(env_kwargs=env_kwargs, seed=p.seed, **small)


def _run(cfg: DQNConfig, name: str, checkpoints: Path | None, keep_nets: bool = False):
    cfg = cfg.replace(checkpoint_dir=str(checkpoints / name) if checkpoints else None)
    nets: list[tuple[int, dict]] = []

    def keep(record, q_network):
        if keep_nets:
            nets.append((record["samples"], copy.deepcopy(q_network.state_dict())))

    result = train(cfg, progress=True, on_save_point=keep)
    record = {
        "name": name,
        "config": cfg.to_dict(),
        "history": result.history,
        "episodes": result.episodes,
        "samples": result.samples,
        "wall_s": result.wall_s,
        "samples_per_s": result.samples_per_s,
    }
    return record, nets, result


def image_dqn(p: RLParams, checkpoints: Path | None = None) -> dict:
    """Section 3.4: the CNN agent on the pixels of the flipper camera, one target."""
    cfg = config(p, p.image, "pixels", "target", target=p.target)
    record, _, _ = _run(cfg, "image", checkpoints)
    return {"runs": [record]}


def feature_dqn(p: RLParams, checkpoints: Path | None = None) -> dict:
    """Section 3.5: the MLP agent on the motion features, with each incentive scheme."""
    runs = []
    for incentive in INCENTIVES:
        cfg = config(p, p.features, "features", "target", target=p.target,
                     incentive=incentive, incentive_c=p.incentive_c)  # fmt: skip
        runs.append(_run(cfg, f"features_{incentive}", checkpoints)[0])
    return {"runs": runs}


def modular_vs_direct(p: RLParams, checkpoints: Path | None = None) -> dict:
    """Section 3.6: cradle, shoot-from-cradle and direct agents; then, at some save points,
    the rule-based modular combination against the direct agent in long games."""
    runs, nets = [], {}
    for task in ("cradle", "shoot_from_cradle", "direct"):
        cfg = config(p, p.modular, "features", task, decision_hz=p.modular_decision_hz,
                     target_obs=p.modular_target_obs)  # fmt: skip
        record, kept, _ = _run(cfg, task, checkpoints, keep_nets=True)
        runs.append(record)
        nets[task] = kept
    seconds = 1000.0 if p.budget == "thesis" else p.long_game_s  # section 3.6.2: 1000 s
    # The same save points of the three runs (they share the schedule).
    n = min(len(v) for v in nets.values())
    step = max(1, n // p.long_game_points)
    picks = list(range(step - 1, n, step))[-p.long_game_points :]
    comparison = []
    for k in picks:
        samples = nets["direct"][k][0]
        policies = {}
        for task in nets:
            bundle = {"network": "mlp", "q_network": nets[task][k][1],
                      "config": runs[0]["config"]}  # fmt: skip
            policies[task] = greedy_policy(load_q_network(bundle))
        seed = p.seed + 10_000 + k
        for eps in sorted({0.0, p.long_game_epsilon}):
            play = dict(seconds=seconds, seed=seed, playfield=p.playfield,
                        decision_hz=p.modular_decision_hz, epsilon=eps,
                        target_obs=p.modular_target_obs)  # fmt: skip
            modular = ModularController(policies["cradle"], policies["shoot_from_cradle"])
            comparison.append({"samples": samples, "epsilon": eps,
                               "modular": long_game(modular, **play),
                               "direct": long_game(policies["direct"], **play)})  # fmt: skip
    return {"runs": runs, "long_games": comparison, "long_game_s": seconds}


def peer_comparison(p: RLParams, checkpoints: Path | None = None) -> dict:
    """Ours against Stable-Baselines3's DQN: same env, budget, seeds and evaluation games."""
    from pipeline.rl.peer import area_under_curve, sb3_dqn

    cfg = config(p, p.features, "features", "target", target=p.target)
    ours, _, result = _run(cfg, "ours", None)
    theirs = sb3_dqn(cfg, games_per_sample=len(result.episodes) / max(result.samples, 1))
    summary = {
        run["name"]: {
            "samples_per_s": run["samples_per_s"],
            "final_eval_mean_return": run["history"][-1]["eval_mean_return"],
            "final_eval_hit_rate": run["history"][-1]["eval_hit_rate"],
            "mean_eval_return_over_save_points": area_under_curve(run["history"]),
        }
        for run in (ours, theirs)
    }
    summary["speed_ratio_ours_over_sb3"] = (
        summary["ours"]["samples_per_s"] / summary["sb3_dqn"]["samples_per_s"]
    )
    return {"runs": [ours, theirs], "summary": summary}
