"""DQN of thesis chapter 3: configuration, eq. 3.6, replay memory, the training loop."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import pipeline.rl.dqn as dqn
import pipeline.sim  # noqa: F401  (registers the environment)
from pipeline.rl import DQNConfig, epsilon, evaluate, train
from pipeline.rl.buffer import ReplayBuffer
from pipeline.rl.checkpoint import SavePoints
from pipeline.rl.evaluate import random_policy
from pipeline.rl.networks import make_q_network

ENV_ID = "pinball/Pinball-v0"
FEATURES = {"obs": "features", "task": "target"}
BOTH_DOWN = 2  # Table 3.1's action 3 (index 2): no flipper up, no swing


def _tiny(**kw) -> DQNConfig:
    """A run of a few seconds: enough samples to cross every schedule at least once."""
    base = dict(
        total_steps=1_200,
        learning_starts=300,
        buffer_size=1_000,
        target_update_interval=200,
        save_every=600,
        eval_games=2,
        eps_decay=2.0,
        hidden=64,
    )
    return DQNConfig(**{**base, **kw})


# --- configuration -----------------------------------------------------------------------


def test_defaults_and_presets_follow_the_thesis():
    d = DQNConfig()
    assert d.batch_size == 32 and d.gamma == 0.99 and d.hidden == 512  # Table 3.4's width
    assert d.resolved_network() == "mlp" and d.learning_rate == 2.5e-4
    img = DQNConfig.thesis_image()
    assert img.env_kwargs["obs"] == "pixels" and img.resolved_network() == "cnn"
    assert (img.total_steps, img.buffer_size, img.learning_rate) == (2_000_000, 100_000, 2.5e-4)
    assert (img.batch_size, img.gamma, img.eval_games) == (32, 0.99, 50)
    feat = DQNConfig.thesis_features(seed=3)
    assert (feat.total_steps, feat.buffer_size, feat.learning_rate) == (500_000, 50_000, 2.5e-4)
    assert feat.resolved_network() == "mlp" and feat.seed == 3 and feat.eval_games == 50
    assert DQNConfig(network="auto", env_kwargs={"obs": "pixels"}).resolved_network() == "cnn"
    assert DQNConfig(**d.to_dict()) == d


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"network": "rnn"}, ["network", "'cnn'", "'mlp'", "'auto'"]),
        ({"vectorization": "threads"}, ["vectorization", "'sync'", "'async'"]),
        ({"loss": "l1"}, ["loss", "'huber'", "'mse'"]),
        ({"env_kwargs": {"obs": "rgb"}}, ["obs", "'features'", "'pixels'"]),
        ({"num_envs": 0}, ["num_envs", ">= 1"]),
        ({"total_steps": 1.5}, ["total_steps"]),
        ({"batch_size": 64, "buffer_size": 32}, ["batch_size", "buffer_size"]),
        ({"gamma": 1.5}, ["gamma", "[0, 1]"]),
        ({"eps_final": 0.5, "eps_start": 0.1}, ["eps_final", "eps_start"]),
        ({"eps_decay": 0}, ["eps_decay"]),
        ({"learning_rate": -1.0}, ["learning_rate"]),
        ({"max_grad_norm": 0.0}, ["max_grad_norm"]),
        ({"device": "gpu7"}, ["device", "'auto'"]),
        ({"network": "mlp", "env_kwargs": {"obs": "pixels"}}, ["mlp", "pixels"]),
    ],
)
def test_bad_values_are_refused_by_name(kw, words):
    with pytest.raises(ValueError) as info:
        DQNConfig(**kw)
    for w in words:
        assert w in str(info.value)


def test_epsilon_follows_eq_3_6():
    start, final, decay = 1.0, 0.05, 10.0
    assert epsilon(0, start, final, decay) == start
    assert epsilon(10, start, final, decay) == pytest.approx(final + (start - final) / math.e)
    assert epsilon(10_000, start, final, decay) == pytest.approx(final)
    values = [epsilon(g, start, final, decay) for g in range(50)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))
    cfg = DQNConfig(eps_start=0.9, eps_final=0.1, eps_decay=4.0)
    assert cfg.epsilon(4) == pytest.approx(0.1 + 0.8 * math.exp(-1.0))


def test_training_decays_epsilon_by_game_count():
    # Each training game is played with eq. 3.6's epsilon of the games finished before it.
    r = train(_tiny(env_kwargs={**FEATURES, "max_steps": 40}, eval_games=0), progress=False)
    assert len(r.episodes) >= 20
    for k, ep in enumerate(r.episodes):
        assert ep["epsilon"] == pytest.approx(r.config.epsilon(k))
    assert [h["episodes"] for h in r.history] == sorted(h["episodes"] for h in r.history)


# --- replay memory -----------------------------------------------------------------------


def _features(n, start=0):
    return np.arange(start, start + n, dtype=np.float32)[:, None].repeat(6, axis=1)


def test_buffer_stores_transitions_and_wraps_around():
    rb = ReplayBuffer((6,), np.float32, capacity=5, seed=0)
    assert len(rb) == 0 and rb.obs.dtype == np.float32
    rb.add(_features(3), [0, 1, 2], [0.5, 1.0, 1.5], _features(3, 1), [False, False, True])
    assert len(rb) == 3
    rb.add(_features(4, 3), [3, 0, 1, 2], [2.0, 2.5, 3.0, 3.5], _features(4, 4), [0, 0, 0, 1])
    assert len(rb) == 5 and rb.pos == 2  # 7 added: the two oldest are overwritten
    assert sorted(rb.obs[:, 0]) == [2, 3, 4, 5, 6]
    b = rb.sample(64)
    # Every sampled transition is one that was added, fields kept together.
    np.testing.assert_array_equal(b.next_obs, b.obs + 1)
    np.testing.assert_allclose(b.rewards, 0.5 * (b.obs[:, 0] + 1))
    np.testing.assert_array_equal(b.actions, b.obs[:, 0].astype(int) % 4)
    np.testing.assert_array_equal(b.terminated, np.isin(b.obs[:, 0], [2, 6]))
    assert set(b.obs[:, 0]) == {2, 3, 4, 5, 6}  # uniform over what is held, not the overwritten


def test_buffer_bootstraps_truncation_only_termination_is_stored():
    # A transition carries no truncation flag at all: a game cut off by its time limit is
    # bootstrapped from next_obs, only a terminal state (drain) stops the TD target.
    rb = ReplayBuffer((6,), np.float32, capacity=4, seed=0)
    rb.add(_features(1), [0], [0.0], _features(1, 1), [False])  # e.g. truncated at 300 frames
    b = rb.sample(1)
    assert b._fields == ("obs", "actions", "rewards", "next_obs", "terminated")
    assert b.terminated.dtype == np.float32 and b.terminated[0] == 0.0


def test_buffer_sampling_is_seeded():
    def batches(seed):
        rb = ReplayBuffer((6,), np.float32, capacity=100, seed=seed)
        rb.add(_features(100), np.zeros(100), np.zeros(100), _features(100, 1), np.zeros(100))
        return [rb.sample(8).obs[:, 0].tolist() for _ in range(3)]

    assert batches(1) == batches(1)
    assert batches(1) != batches(2)


def test_buffer_keeps_frame_stacks_as_uint8_and_shares_their_frames():
    shape = (4, 84, 84)
    rb = ReplayBuffer(shape, np.uint8, capacity=10, seed=0, frame_stack=True)
    frames = np.arange(8, dtype=np.uint8)[:, None, None] * np.ones((84, 84), np.uint8)
    obs = np.stack([frames[i : i + 4] for i in range(4)])  # stacks 0-3, 1-4, 2-5, 3-6
    nxt = np.stack([frames[i + 1 : i + 5] for i in range(4)])
    rb.add(obs, [0, 1, 2, 3], np.zeros(4), nxt, np.zeros(4))
    assert rb.obs.dtype == np.uint8 and rb.next_obs.shape == (10, 84, 84)  # newest frame only
    b = rb.sample(16)
    np.testing.assert_array_equal(b.next_obs[:, :3], b.obs[:, 1:])
    np.testing.assert_array_equal(b.next_obs[:, 3, 0, 0], b.obs[:, 3, 0, 0] + 1)
    assert rb.required_bytes(shape, np.uint8, 100_000, frame_stack=True) < 3.6e9
    assert rb.required_bytes(shape, np.uint8, 100_000) > 5.6e9  # obs and next_obs whole
    with pytest.raises(ValueError, match="frame_stack"):
        rb.add(obs, [0] * 4, np.zeros(4), obs, np.zeros(4))  # next_obs is no shifted stack


def test_buffer_warns_when_it_would_not_fit_in_memory(monkeypatch):
    import pipeline.rl.buffer as buffer

    monkeypatch.setattr(buffer, "available_memory", lambda: 1000)
    with pytest.warns(RuntimeWarning, match="GB"):
        ReplayBuffer((6,), np.float32, capacity=100)


# --- the training loop -------------------------------------------------------------------


def test_td_target_bootstraps_unless_the_game_terminated():
    class Q(torch.nn.Module):  # Q(s', a) = s' * (a + 1): max over a is 4 s'
        def forward(self, x):
            return x[:, :1] * torch.arange(1.0, 5.0)

    rewards = torch.tensor([1.0, 1.0, -0.9])
    next_obs = torch.tensor([[2.0], [2.0], [0.5]])
    terminated = torch.tensor([0.0, 1.0, 0.0])  # a truncated game is stored as not terminated
    y = dqn.td_target(Q(), rewards, next_obs, terminated, gamma=0.99)
    assert torch.allclose(y, torch.tensor([1.0 + 0.99 * 8.0, 1.0, -0.9 + 0.99 * 2.0]))


class _RecordingBuffer(ReplayBuffer):
    """A replay buffer that also keeps every transition added, in order."""

    log: list = []

    def add(self, obs, actions, rewards, next_obs, terminated):
        for row in zip(obs, actions, rewards, next_obs, terminated, strict=True):
            _RecordingBuffer.log.append(tuple(np.copy(x) for x in row))
        super().add(obs, actions, rewards, next_obs, terminated)


def test_autoreset_steps_are_neither_stored_nor_counted(monkeypatch):
    # Gymnasium's next-step autoreset: the step after a game's end returns the new game's
    # first observation. Storing it would teach a transition from a drained ball (or a game
    # out of time) to the start position, which the MDP does not have.
    _RecordingBuffer.log = []
    monkeypatch.setattr(dqn, "ReplayBuffer", _RecordingBuffer)
    env_kwargs = {**FEATURES, "max_steps": 90}  # the ball drains after ~70 steps untouched
    r = train(_tiny(env_kwargs=env_kwargs, eval_games=0), progress=False)
    log = _RecordingBuffer.log
    assert len(log) == r.samples >= 1_200
    ends = np.cumsum([ep["length"] for ep in r.episodes])  # index after each game's last step
    assert ends[-1] <= len(log) and all(ep["length"] <= 90 for ep in r.episodes)
    assert any(ep["terminated"] for ep in r.episodes)  # drained balls ...
    assert any(not ep["terminated"] for ep in r.episodes)  # ... and games out of time
    start, _ = gym.make(ENV_ID, **env_kwargs).reset(seed=0)
    for t in range(len(log) - 1):
        obs, _, _, nxt, term = log[t]
        if t + 1 in ends:  # a new game: its first observation is a start, no continuation
            ep = r.episodes[int(np.searchsorted(ends, t + 1))]
            assert bool(term) == ep["terminated"]
            assert np.allclose(log[t + 1][0][:2], start[:2], atol=0.02)  # ball above the flipper
            assert not np.array_equal(log[t + 1][0], nxt)
        else:
            assert not term
            np.testing.assert_array_equal(log[t + 1][0], nxt)  # the game goes on


def test_sample_count_is_summed_over_envs():
    r = train(_tiny(num_envs=3, env_kwargs={**FEATURES, "max_steps": 60}, eval_games=0), False)
    assert 1_200 <= r.samples < 1_200 + 3
    assert r.episodes[-1]["samples"] <= r.samples
    assert len(r.episodes) >= 3 * (1_200 // 3 // 61) - 3
    assert all(ep["length"] <= 60 for ep in r.episodes)


def _without_wall_time(result):
    return [{k: v for k, v in h.items() if k != "wall_s"} for h in result.history]


def test_training_is_deterministic_given_the_seed():
    a, b = (train(_tiny(seed=7), progress=False) for _ in range(2))
    assert _without_wall_time(a) == _without_wall_time(b)
    assert a.episodes == b.episodes
    for (k, x), (_, y) in zip(
        a.q_network.state_dict().items(), b.q_network.state_dict().items(), strict=True
    ):
        assert torch.equal(x, y), k
    c = train(_tiny(seed=8), progress=False)
    assert c.episodes != a.episodes


def test_async_envs_give_the_same_run_as_sync_envs():
    kw = dict(num_envs=2, total_steps=800, save_every=400, seed=3)
    a = train(_tiny(vectorization="sync", **kw), progress=False)
    b = train(_tiny(vectorization="async", **kw), progress=False)
    assert _without_wall_time(a) == _without_wall_time(b) and a.episodes == b.episodes


def test_save_points_record_history_and_checkpoints(tmp_path):
    seen = []
    cfg = _tiny(checkpoint_dir=str(tmp_path / "ckpt"), total_steps=1_000, save_every=400)
    r = train(cfg, progress=False, on_save_point=lambda rec, net: seen.append(rec["samples"]))
    assert [h["samples"] for h in r.history] == seen == [400, 800, 1_000]  # and the end
    keys = {"samples", "wall_s", "epsilon", "episodes", "eval_mean_return", "eval_mean_score"}
    assert keys | {"eval_hit_rate", "eval_mean_flips", "td_loss"} <= set(r.history[-1])
    assert r.history[0]["td_loss"] is not None and r.samples_per_s > 0
    points = SavePoints(tmp_path / "ckpt")
    assert [p["samples"] for p in points.index()["save_points"]] == [400, 800, 1_000]
    net = dqn.load_q_network(points.load())
    obs = torch.as_tensor(gym.make(ENV_ID).reset(seed=0)[0])[None]
    with torch.no_grad():
        assert torch.equal(net(obs), r.q_network.eval()(obs))


def test_pixel_training_runs_the_cnn_on_shared_frame_stacks():
    # The image path end to end: uint8 stacks in the replay memory (which checks on every
    # add that consecutive stacks overlap, as it stores only the newest frame of next_obs).
    cfg = _tiny(
        env_kwargs={"obs": "pixels", "task": "target", "max_steps": 60},
        total_steps=300,
        learning_starts=100,
        save_every=300,
        eval_games=1,
    )
    r = train(cfg, progress=False)
    assert type(r.q_network).__name__ == "ImageQNetwork"
    assert r.history[-1]["gradient_steps"] > 0 and r.history[-1]["eval_mean_length"] <= 60


def test_evaluation_plays_the_same_games_for_the_same_seed():
    a = evaluate(random_policy(1), FEATURES, games=3, seed=5)
    b = evaluate(random_policy(1), FEATURES, games=3, seed=5)
    assert a == b and a["games"] == 3 and len(a["returns"]) == 3
    assert a["mean_flips"] > 10  # a random policy swings all the time ...
    assert a["mean_return"] < -5  # ... and pays Table 3.2's -0.9 for each swing
    assert a["mean_return"] == pytest.approx(np.mean(a["returns"]))


def _swing_costs(net, seeds) -> np.ndarray:
    """Q(s, both down) - Q(s, a) at the start of the given games, averaged over them."""
    env = gym.make(ENV_ID, **FEATURES)
    obs = np.stack([env.reset(seed=s)[0] for s in seeds])
    with torch.no_grad():
        q = net(torch.as_tensor(obs)).numpy()
    return (q[:, [BOTH_DOWN]] - q).mean(axis=0)


def _has_learned_the_swing_costs(gaps) -> bool:
    # At the start the ball is in the air above the flippers: pressing one button costs
    # Table 3.2's 0.9 now and earns nothing soon, pressing both costs 1.8.
    left, right, _, both = gaps
    return 0.4 < left < 1.4 and 0.4 < right < 1.4 and 1.0 < both < 2.6


def test_training_learns_what_a_swing_costs():
    # 8k samples of the default configuration (Table 3.4's 512-wide MLP). In this budget
    # the agent learns Table 3.2's price of a swing and stops wasting swings: the greedy
    # policy's return climbs from a random policy's ~-100 to about 0. (Aiming at the target
    # takes far more samples; the thesis trained on 5e5.) Two checks: the evaluation return
    # at the last save point, on the same games as a random policy; and the learned Q-values
    # themselves. An untrained network often has a near-constant argmax and swings little,
    # so it can pass the first check, but never the second, asserted below with the same
    # initial weights.
    cfg = DQNConfig(total_steps=8_000, save_every=4_000, eval_games=10, seed=0)
    r = train(cfg, progress=False)
    seed = cfg.seed + dqn.EVAL_SEED_OFFSET
    rand = evaluate(random_policy(0), cfg.env_kwargs, cfg.eval_games, seed)
    last = r.history[-1]
    assert last["eval_mean_return"] > rand["mean_return"] + 50
    assert last["eval_mean_return"] > -2.0 and last["eval_mean_flips"] < 3
    starts = range(seed, seed + cfg.eval_games)
    assert _has_learned_the_swing_costs(_swing_costs(r.q_network, starts))
    torch.manual_seed(cfg.seed)  # the weights train() starts from
    space = gym.make(ENV_ID, **cfg.env_kwargs).observation_space
    untrained = make_q_network("mlp", space)
    assert not _has_learned_the_swing_costs(_swing_costs(untrained, starts))
