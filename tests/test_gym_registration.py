"""``pinball/Pinball-v0`` resolves where :mod:`pipeline.sim` was never imported: a fresh
interpreter and Stable-Baselines3's ``SubprocVecEnv`` workers, via the ``module:id`` form."""

import subprocess
import sys

import numpy as np

MODULE_ENV_ID = "pipeline.sim:pinball/Pinball-v0"

FRESH = f"""
import sys
import gymnasium
assert "pipeline.sim" not in sys.modules
env = gymnasium.make({MODULE_ENV_ID!r})
obs, _ = env.reset(seed=0)
obs, *_ = env.step(env.action_space.sample())
assert "pipeline.sim" in sys.modules
print(env.spec.id, obs.shape)
"""


def test_fresh_process_makes_the_env_without_importing_pipeline_sim():
    done = subprocess.run([sys.executable, "-c", FRESH], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[0] == "pinball/Pinball-v0"


def test_sb3_subproc_vec_env_spawn_workers_reset_and_step():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    envs = make_vec_env(
        MODULE_ENV_ID,
        n_envs=2,
        seed=0,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "spawn"},  # workers import nothing of this process
    )
    try:
        obs = envs.reset()
        assert obs.shape == (2, *envs.observation_space.shape)
        for _ in range(5):
            obs, rewards, dones, infos = envs.step(np.array([2, 2]))  # both flippers down
        assert obs.shape[0] == rewards.shape[0] == dones.shape[0] == len(infos) == 2
        assert np.isfinite(rewards).all()
    finally:
        envs.close()
