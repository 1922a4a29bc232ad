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


class HoldingSweep(BaseModel):
    """The small sweep that chose ``rl.holding_cost`` (``make holding-sweep``): the direct
    agent (the one whose greedy long games kept the ball) trained at each cost for
    ``samples``, then long games of ``long_game_s``, over ``seeds``."""

    model_config = ConfigDict(extra="forbid")
    costs: list[float] = Field(default_factory=lambda: [0.0, 0.01, 0.03, 0.1, 0.3])
    samples: int = Field(100_000, gt=0)
    seeds: list[int] = Field(default_factory=lambda: [7, 8], min_length=1)
    long_game_s: float = Field(300.0, gt=0)
    # The chosen cost is the smallest one at which the greedy direct agent keeps the ball
    # still on a bat for at most this share of its long games (mean over the seeds).
    max_held_share: float = Field(0.1, gt=0, lt=1)


class RunSize(BaseModel):
    """Budget of one kind of run in the ``small`` preset."""

    model_config = ConfigDict(extra="forbid")
    samples: int = Field(gt=0)
    save_every: int = Field(gt=0)
    eval_games: int = Field(ge=1)


class ThesisLongGames(BaseModel):
    """Section 3.6.2's long games at the thesis budget."""

    model_config = ConfigDict(extra="forbid")
    seconds: float = Field(1000.0, gt=0)  # "1000 second games"
    points: int = Field(5, ge=2)  # save points they are played at: early to late


class RLParams(BaseModel):
    """``params.yaml``'s ``rl`` section."""

    model_config = ConfigDict(extra="forbid")
    # Every agent is trained once per seed; a finding needs all of them (three or more).
    seeds: list[int] = Field(default_factory=lambda: [7, 8, 9], min_length=1)
    workers: int = Field(2, ge=1)  # processes the (setup, seed) runs share out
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
    # The ablation beyond the thesis: -holding_cost per decision while a still ball lies on a
    # raised bat, for every agent that can hold (the feature, cradle, shoot and direct agents),
    # run beside the thesis' setup (cost 0). Chosen by rl.holding_sweep.
    holding_cost: float = Field(0.1, gt=0)
    holding_sweep: HoldingSweep = Field(default_factory=lambda: HoldingSweep())
    image: RunSize
    features: RunSize
    modular: RunSize
    long_game_s: float = Field(100.0, gt=0)  # small budget
    long_game_points: int = Field(4, ge=1)  # save points at which the long games are played
    thesis_long_games: ThesisLongGames = Field(default_factory=lambda: ThesisLongGames())
    # The headline evaluation (decision of issue 22: the Nature DQN protocol): the save
    # points' evaluation games and the long games are played with this epsilon, and greedily
    # beside them. Greedy alone is an artefact: a policy that holds a still ball holds it for
    # ever (it sees the same state at every decision).
    eval_epsilon: float = Field(0.05, gt=0.0, le=1.0)

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, seeds: list[int]) -> list[int]:
        if len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
            raise ValueError(f"seeds must be distinct ints >= 0, got {seeds}")
        return seeds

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


SETUPS = ("thesis", "holding")  # the thesis' rewards; the same with the holding cost


def holding_cost(p: RLParams, setup: str) -> float:
    """The holding cost of ``setup``: 0 in the thesis' setup, ``rl.holding_cost`` in the
    ablation."""
    if setup not in SETUPS:
        raise ValueError(f"setup {setup!r} is not one of {list(SETUPS)}")
    return p.holding_cost if setup == "holding" else 0.0


def config(p: RLParams, size: RunSize, obs: str, task: str, seed: int, **env: Any) -> DQNConfig:
    """The DQN configuration of one run: the budget's preset with this run's env and seed.

    ``env`` may override ``decision_hz`` (default ``p.decision_hz``) and add any other
    keyword of the env (``holding_cost``, ``incentive``, ...)."""
    env_kwargs = {"obs": obs, "task": task, "playfield": p.playfield,
                  "decision_hz": p.decision_hz, **env}  # fmt: skip
    if not env_kwargs.get("holding_cost"):
        env_kwargs.pop("holding_cost", None)  # the thesis' setup: the env's own default
    common = dict(env_kwargs=env_kwargs, seed=seed, eval_epsilon=p.eval_epsilon)
    if p.budget == "thesis":
        preset = DQNConfig.thesis_image if obs == "pixels" else DQNConfig.thesis_features
        return preset(**common)
    small = dict(
        total_steps=size.samples,
        save_every=size.save_every,
        eval_games=size.eval_games,
        learning_starts=min(1000, size.samples // 10),
    )
    if obs == "pixels":  # frames are 28 KB a transition: a smaller memory
        small.update(buffer_size=min(10_000, size.samples), train_frequency=4)
    return DQNConfig(**common, **small)


def _run(cfg: DQNConfig, name: str, checkpoints: Path | None, keep_nets: bool = False,
         progress: bool = True):  # fmt: skip
    cfg = cfg.replace(checkpoint_dir=str(checkpoints / name) if checkpoints else None)
    nets: list[tuple[int, dict]] = []

    def keep(record, q_network):
        if keep_nets:
            nets.append((record["samples"], copy.deepcopy(q_network.state_dict())))

    result = train(cfg, progress=progress, on_save_point=keep)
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


def _random_baseline(cfg: DQNConfig, seed: int) -> dict:
    """A uniformly random policy on the run's own evaluation games: what 'learnt' beats."""
    from pipeline.rl.dqn import EVAL_SEED_OFFSET
    from pipeline.rl.evaluate import evaluate, random_policy

    games = max(cfg.eval_games, 1)
    ev = evaluate(random_policy(seed), cfg.env_kwargs, games, cfg.seed + EVAL_SEED_OFFSET)
    return {"mean_return": ev["mean_return"], "hit_rate": ev["hit_rate"], "games": games}


def image_dqn(p: RLParams, seed: int, setup: str = "thesis", checkpoints: Path | None = None,
              progress: bool = True) -> dict:  # fmt: skip
    """Section 3.4: the CNN agent on the pixels of the flipper camera, one target."""
    cfg = config(p, p.image, "pixels", "target", seed, target=p.target,
                 holding_cost=holding_cost(p, setup))  # fmt: skip
    record, _, _ = _run(cfg, "image", checkpoints, progress=progress)
    return {"runs": [record]}


def feature_dqn(p: RLParams, seed: int, setup: str = "thesis", checkpoints: Path | None = None,
                progress: bool = True) -> dict:  # fmt: skip
    """Section 3.5: the MLP agent on the motion features, with each incentive scheme; and a
    random policy on the same evaluation games (the baseline of 'the agent learns')."""
    runs = []
    for incentive in INCENTIVES:
        cfg = config(p, p.features, "features", "target", seed, target=p.target,
                     incentive=incentive, incentive_c=p.incentive_c,
                     holding_cost=holding_cost(p, setup))  # fmt: skip
        runs.append(_run(cfg, f"features_{incentive}", checkpoints, progress=progress)[0])
    return {"runs": runs, "random": _random_baseline(cfg, seed)}


def modular_vs_direct(p: RLParams, seed: int, setup: str = "thesis",
                      checkpoints: Path | None = None, progress: bool = True) -> dict:  # fmt: skip
    """Section 3.6: cradle, shoot-from-cradle and direct agents; then, at some save points,
    the rule-based modular combination against the direct agent in long games, played with
    ``rl.eval_epsilon`` (the headline) and greedily."""
    runs, nets = [], {}
    for task in ("cradle", "shoot_from_cradle", "direct"):
        cfg = config(p, p.modular, "features", task, seed, decision_hz=p.modular_decision_hz,
                     target_obs=p.modular_target_obs,
                     holding_cost=holding_cost(p, setup))  # fmt: skip
        record, kept, _ = _run(cfg, task, checkpoints, keep_nets=True, progress=progress)
        runs.append(record)
        nets[task] = kept
    thesis = p.budget == "thesis"
    seconds = p.thesis_long_games.seconds if thesis else p.long_game_s
    points = p.thesis_long_games.points if thesis else p.long_game_points
    # The same save points of the three runs (they share the schedule), evenly to the last.
    n = min(len(v) for v in nets.values())
    step = max(1, n // points)
    picks = list(range(n - 1, -1, -step))[:points][::-1]
    comparison = []
    for k in picks:
        samples = nets["direct"][k][0]
        policies = {}
        for task in nets:
            bundle = {"network": "mlp", "q_network": nets[task][k][1],
                      "config": runs[0]["config"]}  # fmt: skip
            policies[task] = greedy_policy(load_q_network(bundle))
        game_seed = seed + 10_000 + k
        for eps in (0.0, p.eval_epsilon):
            play = dict(seconds=seconds, seed=game_seed, playfield=p.playfield,
                        decision_hz=p.modular_decision_hz, epsilon=eps,
                        target_obs=p.modular_target_obs)  # fmt: skip
            modular = ModularController(policies["cradle"], policies["shoot_from_cradle"])
            comparison.append({"samples": samples, "epsilon": eps,
                               "modular": long_game(modular, **play),
                               "direct": long_game(policies["direct"], **play)})  # fmt: skip
    return {"runs": runs, "long_games": comparison, "long_game_s": seconds}


def peer_comparison(p: RLParams, seed: int, setup: str = "thesis",
                    checkpoints: Path | None = None, progress: bool = True,
                    ours: dict | None = None) -> dict:  # fmt: skip
    """Ours against Stable-Baselines3's DQN: same env, budget, seed and evaluation games.

    ``ours``: our run of this very configuration, already made (the features experiment's
    original-incentive agent of the same seed and setup is one: the same env, seed and
    schedule), so that only SB3 trains; refused if its configuration is another."""
    from pipeline.rl.peer import area_under_curve, sb3_dqn

    cfg = config(p, p.features, "features", "target", seed, target=p.target,
                 holding_cost=holding_cost(p, setup))  # fmt: skip
    if ours is None:
        ours, _, result = _run(cfg, "ours", None, progress=progress)
        games = len(result.episodes)
    else:
        _same_run(cfg, ours["config"])
        ours = {**ours, "name": "ours", "made_as": ours["name"]}
        games = ours["history"][-1]["episodes"]
    theirs = sb3_dqn(cfg, games_per_sample=games / max(ours["samples"], 1))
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


def _same_run(cfg: DQNConfig, made: dict) -> None:
    """Refuse a run made under another configuration than ``cfg`` (the incentive 'none' is
    the env's default, and its C then changes nothing)."""

    def plain(d: dict) -> dict:
        env = dict(d["env_kwargs"])
        if env.get("incentive", "none") == "none":
            env.pop("incentive", None)
            env.pop("incentive_c", None)
        return {**{k: v for k, v in d.items() if k != "checkpoint_dir"}, "env_kwargs": env}

    want, got = plain(cfg.to_dict()), plain(made)
    if want != got:
        diff = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
        raise ValueError(f"the run given as ours was made under another configuration ({diff})")


EXPERIMENTS = {
    "image": image_dqn,
    "features": feature_dqn,
    "modular": modular_vs_direct,
    "peer": peer_comparison,
}
# The experiments the holding-cost ablation applies to: their agents can hold a still ball
# (the image agent's budget is a GPU's; the peer compares learners on the thesis' setup).
ABLATED = ("features", "modular")


def jobs(p: RLParams, experiment: str) -> list[tuple[str, str, int]]:
    """The (experiment, setup, seed) runs of ``experiment``: every seed, and for the
    experiments in :data:`ABLATED` both setups."""
    setups = SETUPS if experiment in ABLATED else ("thesis",)
    return [(experiment, setup, seed) for setup in setups for seed in p.seeds]


def run_job(p: RLParams, job: tuple[str, str, int], checkpoints: Path | None = None,
            progress: bool = False, **extra: Any) -> dict:  # fmt: skip
    """One (experiment, setup, seed) run: the experiment's result with its setup and seed.
    ``extra``: keyword arguments of the experiment (the peer's ``ours``)."""
    experiment, setup, seed = job
    where = checkpoints / f"{setup}_seed{seed}" if checkpoints else None
    result = EXPERIMENTS[experiment](p, seed, setup, where, progress=progress, **extra)
    return {"experiment": experiment, "setup": setup, "seed": seed,
            "holding_cost": holding_cost(p, setup), **result}  # fmt: skip


def job_worker(args: tuple) -> dict:
    """:func:`run_job` in a worker process: ``(rl params as a dict, job, checkpoints)``, and
    optionally a dict of the experiment's keyword arguments."""
    params, job, checkpoints, *extra = args
    where = Path(checkpoints) if checkpoints else None
    return run_job(RLParams.model_validate(params), job, where, **(extra[0] if extra else {}))
