"""Stable-Baselines3's own tools take an HDPG model unchanged (skipped without SB3)."""
import gymnasium as gym
import numpy as np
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


ENV = "InvertedPendulum-v4"
KW = dict(dim=32, seed=0, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2)


def test_a_user_sb3_callback_gets_sb3s_calls():
    from stable_baselines3.common.callbacks import BaseCallback

    class Counter(BaseCallback):
        def __init__(self):
            super().__init__()
            self.seen, self.rollouts, self.ends, self.started = [], 0, 0, False

        def _on_training_start(self):
            self.started = self.model.num_timesteps == 0

        def _on_rollout_start(self):
            self.rollouts += 1

        def _on_step(self):
            self.seen.append(self.num_timesteps)
            return True

        def _on_rollout_end(self):
            self.ends += 1

    cb = Counter()
    model = HDPG(ENV, **KW)
    model.learn(1500, callback=cb)
    assert cb.started and cb.rollouts == cb.ends == 3 and cb.n_calls == 1500
    assert cb.seen == list(range(1, 1501))  # num_timesteps advances step by step
    assert cb.training_env is model.get_env() and cb.model is model
    model.close()


def test_an_sb3_callback_returning_false_stops_after_that_batch():
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAt(BaseCallback):
        def _on_step(self):
            return self.num_timesteps < 700

    model = HDPG(ENV, **KW)
    model.learn(5000, callback=StopAt())
    assert model.num_timesteps == 1000 and model.num_updates == 1  # batch 2 not trained on
    model.close()


def test_sb3_checkpoint_eval_stop_on_threshold_and_callback_list(tmp_path):
    from stable_baselines3.common.callbacks import (CallbackList, CheckpointCallback,
                                                    EvalCallback,
                                                    StopTrainingOnRewardThreshold)
    ckpt = CheckpointCallback(save_freq=500, save_path=str(tmp_path / "ck"), name_prefix="m")
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1.0, verbose=0)  # any reward
    ev = EvalCallback(gym.make(ENV), eval_freq=1000, n_eval_episodes=2,
                      best_model_save_path=str(tmp_path / "best"),
                      callback_on_new_best=stop, verbose=0)
    model = HDPG(ENV, **KW)
    model.learn(5000, callback=CallbackList([ckpt, ev]))
    # the first evaluation (at 1000 steps) is a new best above the threshold: stop there
    assert model.num_timesteps == 1000 and ev.best_mean_reward > -1.0
    saved = sorted(p.name for p in (tmp_path / "ck").iterdir())
    assert saved == ["m_1000_steps.zip", "m_500_steps.zip"]
    loaded = HDPG.load(tmp_path / "ck" / "m_500_steps.zip")
    assert loaded.num_timesteps == 500
    assert HDPG.load(tmp_path / "best" / "best_model").num_timesteps == 1000
    model.close()


@pytest.mark.parametrize("kind", ["dummy", "subproc", "vecnormalize"])
def test_sb3_vec_envs_train(kind):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize
    venv = make_vec_env(ENV, n_envs=2, seed=0,
                        vec_env_cls=SubprocVecEnv if kind == "subproc" else None)
    if kind == "vecnormalize":
        venv = VecNormalize(venv)
    model = HDPG(venv, **KW)
    model.learn(2000)
    assert model.num_timesteps == 2000 and model.num_envs == 2 and model.episodes > 10
    assert model.env_id == ENV and model.get_env() is venv
    assert (model.get_vec_normalize_env() is venv) == (kind == "vecnormalize")
    assert np.isfinite(model.mean_return_100)
    venv.close()
