"""The Gymnasium environment of thesis chapter 3: API, actions, rewards, tasks, vectors."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pipeline.sim  # noqa: F401  (registers the environment)
from pipeline.sim.env import (
    INCENTIVE_UNIT_M,
    TASKS,
    PinballEnv,
    field_incentive,
    horizontal_incentive,
)

ENV_ID = "pinball/Pinball-v0"
# Table 3.1, written out here rather than imported: (left up, right up) for actions 0..3.
TABLE_3_1 = {0: (True, False), 1: (False, True), 2: (False, False), 3: (True, True)}
BOTH_DOWN = 2


def _no_ball(env):
    """Take the ball off the table, so that only the flippers act."""
    env.game.ball.remove()
    env._remember_ball()


def _aimed_at(env, name, dist=0.05, speed=2.0, behind=False):
    """Place the ball ``dist`` in front of (or behind) target ``name``, flying at its face."""
    t = env.game.pf.targets[name]
    nx, ny = math.cos(math.radians(t.facing_deg)), math.sin(math.radians(t.facing_deg))
    s = -1.0 if behind else 1.0
    cx, cy = t.center
    env.place_ball((cx + s * dist * nx, cy + s * dist * ny), (-s * speed * nx, -s * speed * ny))


@pytest.mark.parametrize("obs", ["features", "pixels"])
@pytest.mark.parametrize("task", TASKS)
def test_check_env_passes(task, obs):
    env = gym.make(ENV_ID, task=task, obs=obs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning is a failure too
        check_env(env.unwrapped)
    env.close()


def test_make_and_spaces():
    env = gym.make(ENV_ID, obs="pixels", task="direct")
    assert env.observation_space.shape == (4, 84, 84)
    assert env.observation_space.dtype == np.uint8
    assert env.action_space == gym.spaces.Discrete(4)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    feat = gym.make(ENV_ID).observation_space
    assert feat.shape == (6,) and feat.dtype == np.float32
    tb = env.unwrapped.game.pf.table
    assert feat.low[:2] == pytest.approx([tb.x_min, tb.y_min])
    assert feat.high[:2] == pytest.approx([tb.x_max, tb.y_max])


def test_target_obs_appends_the_wanted_targets_centre():
    made = gym.make(ENV_ID, task="direct", decision_hz=10, target_obs=True)
    assert made.observation_space.shape == (8,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(made.unwrapped)
    env = made.unwrapped
    wanted = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        assert tuple(obs[6:]) == pytest.approx(env.game.pf.targets[info["target"]].center)
        wanted.add(info["target"])
    assert len(wanted) > 1  # random targets, each told
    env.target = "B"  # a long game's new target after a hit
    obs, *_ = env.step(BOTH_DOWN)
    assert tuple(obs[6:]) == pytest.approx(env.game.pf.targets["B"].center)
    with pytest.raises(ValueError, match="target_obs"):
        PinballEnv(obs="pixels", target_obs=True)


def test_bad_arguments_are_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match="task='shoot'.*target"):
        PinballEnv(task="shoot")
    with pytest.raises(ValueError, match="obs="):
        PinballEnv(obs="rgb")
    with pytest.raises(ValueError, match="target 'Z' unknown"):
        PinballEnv(target="Z")
    with pytest.raises(ValueError, match="cradle"):
        PinballEnv(task="cradle", incentive="field")


def test_pixel_stack_holds_the_last_four_frames():
    env = PinballEnv(obs="pixels")
    obs0, _ = env.reset(seed=0)
    assert all(np.array_equal(obs0[0], f) for f in obs0)  # reset: the first frame, four times
    obs1, *_ = env.step(0)
    assert np.array_equal(obs1[:3], obs0[1:])
    assert not np.array_equal(obs1[3], obs0[3])  # the ball fell, the left bat rose


@pytest.mark.parametrize("action", sorted(TABLE_3_1))
def test_actions_move_the_flippers_of_table_3_1(action):
    env = PinballEnv()
    env.reset(seed=0)
    _no_ball(env)
    for _ in range(3):  # 60 ms: a full stroke
        obs, *_ = env.step(action)
    left, right = TABLE_3_1[action]
    assert (env.game.flipper_up("left"), env.game.flipper_up("right")) == (left, right)
    assert tuple(obs[4:6]) == (float(left), float(right))


def test_each_flipper_swing_costs_0_9():
    env = PinballEnv()
    env.reset(seed=0)
    _no_ball(env)
    rewards = [env.step(a)[1] for a in (0, 0, 3, 2, 3, 1)]
    # press L, hold, press R, release both, press both, release L (no cost)
    assert rewards == pytest.approx([-0.9, 0.0, -0.9, 0.0, -1.8, 0.0])


def test_flipper_hitting_the_ball_earns_1():
    env = PinballEnv()
    env.reset(seed=0)
    g = env.game
    spec, bat = g.pf.flippers["left"], g.bats["left"]
    a = bat.rest + bat.dir * math.pi / 2  # the bat's upper face looks this way
    s = 0.5 * spec.length
    off = 0.5 * (spec.base_radius + spec.tip_radius) + g.pf.ball.radius + 0.001
    env.place_ball(
        (
            spec.pivot[0] + s * math.cos(bat.rest) + off * math.cos(a),
            spec.pivot[1] + s * math.sin(bat.rest) + off * math.sin(a),
        )
    )
    _, r, *_, info = env.step(0)
    assert info["flipper_hits"] == ["left"]
    assert r == pytest.approx(-0.9 + 1.0)
    _, r, *_, info = env.step(0)  # holding the bat up is neither a swing nor a second hit
    assert info["flipper_hits"] == [] and r == 0.0


def test_shot_from_the_cradle_counts_as_a_flipper_hit():
    # The ball never leaves the bat, so no contact begins: the hit must still count.
    env = PinballEnv(task="shoot_from_cradle", cradle_side="left", target="A")
    env.reset(seed=0)
    for _ in range(3):
        env.step(BOTH_DOWN)  # let the ball roll down the falling bat
    _, r, *_, info = env.step(0)
    assert info["flipper_hits"] == ["left"]
    assert r == pytest.approx(0.1)


def test_hitting_the_target_earns_10():
    env = PinballEnv(target="A")
    env.reset(seed=0)
    _aimed_at(env, "A")
    _, r, terminated, _, info = env.step(BOTH_DOWN)
    assert r == 10.0 and info["target_hits"] == 1 and not terminated


def test_other_targets_and_the_back_of_the_target_earn_nothing():
    env = PinballEnv(target="B")
    env.reset(seed=0)
    _aimed_at(env, "A")
    assert env.step(BOTH_DOWN)[1] == 0.0
    env = PinballEnv(target="A")
    env.reset(seed=0)
    _aimed_at(env, "A", behind=True)
    assert env.step(BOTH_DOWN)[1] == 0.0


def test_shoot_from_cradle_ends_at_the_first_hit_of_its_target():
    env = PinballEnv(task="shoot_from_cradle", cradle_side="left")
    env.reset(seed=0, options={"target": "A"})
    assert env.target == "A"
    _aimed_at(env, "A")
    _, r, terminated, truncated, info = env.step(0)  # left is held already: no swing
    assert terminated and not truncated and r == 10.0 and info["target"] == "A"


def test_drain_terminates_the_episode():
    env = PinballEnv()
    env.reset(seed=0)
    # Down the left outlane, just above the drain line.
    env.place_ball((env.game.pf.table.x_min + 0.03, env.game.pf.drain.y + 0.045), (0.0, -2.0))
    for _ in range(5):
        obs, r, terminated, truncated, info = env.step(BOTH_DOWN)
        if terminated:
            break
    assert terminated and not truncated
    assert any(e.kind == "drain" for e in info["events"])
    assert not env.game.ball_in_play
    # Off the table the features keep the last known position, with zero velocity.
    assert obs[2:4].tolist() == [0.0, 0.0] and obs[1] < 0.0


def test_episode_is_truncated_after_max_steps():
    env = PinballEnv(max_steps=5)
    env.reset(seed=0)
    _no_ball(env)
    flags = [env.step(BOTH_DOWN)[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]


def test_default_durations_follow_the_thesis():
    assert PinballEnv(task="target").max_steps == 300  # 300 frames, section 3.3
    assert PinballEnv(task="cradle").max_steps == 200  # 4 s at 50 Hz, section 3.6.1.1
    assert PinballEnv(task="direct", decision_hz=25).max_steps == 125  # 5 s, section 3.6.1.3


def test_a_ball_resting_on_a_held_flipper_is_cradled():
    env = PinballEnv(task="cradle")
    env.reset(seed=0)
    env.game.cradle("left")
    env._remember_ball()
    rewards = []
    for _ in range(20):
        _, r, terminated, _, info = env.step(0)  # keep the left bat up: no flip
        rewards.append(r)
        if terminated:
            break
    assert terminated and info["cradled"]
    assert rewards == [0.0] * 9 + [1.0]  # held still for 0.2 s = 10 steps at 50 Hz


def test_cradled_ends_when_the_ball_leaves_the_cradle():
    """The modular controller hands over on ``cradled`` in the direct task's long games: a
    flag left True after the shot handed the flying ball straight back to the shooter."""
    env = PinballEnv(task="direct", decision_hz=10)
    env.reset(seed=0)
    env.game.cradle("left")
    env._remember_ball()
    info = {}
    for _ in range(3):  # held up, the ball still on the bat: cradled after 0.2 s
        _, _, _, _, info = env.step(0)
    assert info["cradled"]
    env.step(2)  # release: the ball rolls off the lowered bat
    _, _, _, _, info = env.step(0)  # flip it up the table
    assert not info["cradled"]


def test_cradle_task_charges_0_1_per_flip():
    env = PinballEnv(task="cradle")
    env.reset(seed=0)
    _no_ball(env)
    assert [env.step(a)[1] for a in (3, 2, 0)] == pytest.approx([-0.2, 0.0, -0.1])


def test_tasks_start_as_the_thesis_says():
    env = PinballEnv(task="target", noise=0.0)
    env.reset(seed=0)
    assert env.game.ball_state()[:2] == pytest.approx(env.game.pf.starts["above_left_flipper"])
    env = PinballEnv(task="shoot_from_cradle", cradle_side="right")
    _, info = env.reset(seed=0)
    assert env.game.bats["right"].pressed and info["target"] in env.game.pf.targets
    starts, targets = set(), set()
    env = PinballEnv(task="direct")
    for seed in range(8):
        _, info = env.reset(seed=seed)
        starts.add(env.game.ball_state()[:2])
        targets.add(info["target"])
    assert len(starts) == 8 and len(targets) > 1  # random drops, random targets


def test_incentive_equations():
    c, u = 2.0, INCENTIVE_UNIT_M
    assert field_incentive((0.3, 0.4), (0.3, 0.4), c) == c
    assert field_incentive((0.3 + u, 0.4), (0.3, 0.4), c) == pytest.approx(c / 2)  # eq. 3.7
    assert field_incentive((0.3, 0.4 - 2 * u), (0.3, 0.4), c) == pytest.approx(c / 5)
    target = (0.25, 0.42)
    # eq. 3.8: the crossing point is interpolated between the two positions.
    assert horizontal_incentive((0.1, 0.40), (0.3, 0.44), target, c) == pytest.approx(
        c / (abs(0.2 - 0.25) / u + 1)
    )
    assert horizontal_incentive((0.25, 0.43), (0.25, 0.41), target, c) == pytest.approx(c)
    assert horizontal_incentive((0.1, 0.40), (0.1, 0.41), target, c) == 0.0  # no crossing


@pytest.mark.parametrize("incentive", ["field", "horizontal"])
def test_incentives_are_added_to_the_reward(incentive):
    env = PinballEnv(target="A", incentive=incentive, incentive_c=2.0)
    env.reset(seed=0)
    start = (0.15, 0.41)  # below A's line, rising through it within the step
    env.place_ball(start, (0.0, 1.0))
    _, r, *_, info = env.step(BOTH_DOWN)
    target = env.game.pf.targets["A"].center
    if incentive == "field":
        expected = field_incentive(info["ball"][:2], target, 2.0)
    else:
        expected = horizontal_incentive(start, info["ball"][:2], target, 2.0)
    assert expected > 0.1 and r == pytest.approx(expected)
    _, r, *_, info = env.step(BOTH_DOWN)  # still rising: no second crossing
    if incentive == "horizontal":
        assert r == 0.0


@pytest.mark.parametrize("obs", ["features", "pixels"])
def test_same_seed_and_actions_give_the_same_episode(obs):
    def episode(seed):
        env = PinballEnv(task="direct", obs=obs)
        o, info = env.reset(seed=seed)
        out, actions = [o], np.random.default_rng(5).integers(0, 4, 60)
        for a in actions:
            o, r, te, tr, info = env.step(int(a))
            out.append((o, r))
            if te or tr:
                break
        return out

    a, b = episode(11), episode(11)
    assert len(a) == len(b)
    assert all(
        np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a[1:], b[1:], strict=True)
    )
    assert not np.array_equal(episode(12)[0], a[0])


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_env_steps_n_instances(mode):
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, obs="pixels", task="direct")
    try:
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (2, 4, 84, 84) and obs.dtype == np.uint8
        obs, rew, term, trunc, info = envs.step(np.array([0, 3]))
        assert obs.shape == (2, 4, 84, 84) and rew.shape == term.shape == trunc.shape == (2,)
        assert "score" in info
    finally:
        envs.close()
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode)
    try:
        envs.reset(seed=0)
        obs, *_ = envs.step(np.array([1, 2]))
        assert obs.shape == (2, 6) and obs.dtype == np.float32
    finally:
        envs.close()


def test_rgb_render_shows_the_table():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=(128, 285))
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (285, 128, 3) and img.dtype == np.uint8
