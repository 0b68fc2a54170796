"""Stable-Baselines3's own tools take an HDPG model unchanged (skipped without SB3)."""
import gymnasium as gym
import pytest

from hdpg import HDPG

sb3 = pytest.importorskip("stable_baselines3")


def test_evaluate_policy_single_and_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    model = HDPG("InvertedPendulum-v4", dim=64, seed=0, update_every=500)
    model.learn(1000)
    mean1, std1 = evaluate_policy(model, gym.make("InvertedPendulum-v4"), n_eval_episodes=2,
                                  deterministic=True)
    venv = make_vec_env("InvertedPendulum-v4", n_envs=2, seed=0)
    mean2, std2 = evaluate_policy(model, venv, n_eval_episodes=4, deterministic=True)
    assert mean1 > 0 and mean2 > 0
    model.close()
