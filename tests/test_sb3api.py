"""SB3's model API on HDPG (hdpg/sb3api.py): the policy-first constructor, SB3's
hyperparameter names, learn()'s SB3 arguments and the methods, without SB3 installed;
then, with SB3 (skipped without it), SB3's own tools, callbacks and VecEnvs taking an
HDPG model unchanged (hdpg/sb3env.py, hdpg.callbacks.SB3Callback)."""
import importlib.util

import gymnasium as gym
import numpy as np
import pytest

from hdpg import HDPG

needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None,
    reason="stable-baselines3 is not installed (pip install 'hdpg[compare]')")

ENV = "InvertedPendulum-v4"
SMALL = dict(dim=32, seed=1)


def test_policy_first_constructor_and_sb3_names():
    m = HDPG("MlpPolicy", ENV, learning_rate=3e-4, n_steps=400, batch_size=100, n_epochs=3,
             gamma=0.98, gae_lambda=0.9, clip_range=0.1, normalize_advantage=False,
             device="cpu", tensorboard_log=None, verbose=0, **SMALL)
    c = m.config
    assert (c.lr, c.update_every, c.minibatch_size, c.epochs, c.gamma, c.gae_lambda,
            c.clip_eps, c.norm_adv) == (3e-4, 400, 100, 3, 0.98, 0.9, 0.1, False)
    assert m.env_id == ENV and m.n_envs == 1 and m.get_env() is m.env
    assert m.get_vec_normalize_env() is None
    m.close()
    # n_steps is per env in SB3; update_every counts every env's steps
    m = HDPG("MlpPolicy", ENV, n_steps=300, num_envs=2, **SMALL)
    assert m.config.update_every == 600
    m.close()
    assert HDPG(ENV, 48).dim == 48  # HDPG(env, D) still works


@pytest.mark.parametrize("kwargs, match", [
    (dict(device="cuda"), "CPU only"),
    (dict(policy_kwargs=dict(net_arch=[64, 64])), "no network"),
    (dict(learning_rate=1e-3, lr=1e-4), "not both"),
])
def test_sb3_options_hdpg_cannot_honour(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HDPG("MlpPolicy", ENV, **SMALL, **kwargs)


def test_policy_name_without_env_and_bad_second_argument():
    with pytest.raises(ValueError, match="after the policy name"):
        HDPG("MlpPolicy")
    with pytest.raises(TypeError, match="second argument"):
        HDPG(ENV, "Pendulum-v1")


def test_get_and_set_parameters_copy_a_model(tmp_path):
    a = HDPG(ENV, update_every=500, **SMALL)
    a.learn(1000)
    params = a.get_parameters()
    assert {"H", "B", "C", "M_re", "M_im", "obs_mean"} <= set(params)
    params["C"][:] += 1.0  # a copy: the model is untouched
    assert not np.array_equal(params["C"], a.actor.C)
    b = HDPG(ENV, update_every=500, dim=32, seed=9)
    b.set_parameters(a.get_parameters())
    for name in ("H", "B", "C", "M_re", "M_im", "obs_mean", "obs_var"):
        np.testing.assert_array_equal(b.get_parameters()[name], a.get_parameters()[name])
    obs = np.linspace(-0.1, 0.1, 4)
    np.testing.assert_array_equal(b.predict(obs, deterministic=True)[0],
                                  a.predict(obs, deterministic=True)[0])
    a.save(tmp_path / "a.npz")
    c = HDPG(ENV, update_every=500, dim=32, seed=4)
    c.set_parameters(str(tmp_path / "a.npz"))
    np.testing.assert_array_equal(c.actor.C, a.actor.C)
    with pytest.raises(ValueError, match="unknown parameter"):
        c.set_parameters({"C": a.actor.C, "weights": np.zeros(3)}, exact_match=False)
    with pytest.raises(ValueError, match="missing parameter"):
        c.set_parameters({"C": a.actor.C})
    for m in (a, b, c):
        m.close()


def test_set_random_seed_makes_training_reproducible():
    runs = []
    for _ in range(2):
        m = HDPG(ENV, update_every=500, **SMALL)
        m.learn(500)
        m.set_random_seed(123)
        m.learn(1000)
        runs.append(m.actor.C.copy())
        m.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    m = HDPG(ENV, update_every=500, **SMALL)
    m.learn(500)
    m.learn(1000)  # the same run without the reseed differs
    assert not np.array_equal(m.actor.C, runs[0])
    m.close()


def test_learn_takes_sb3_arguments_and_verbose_prints(capsys):
    m = HDPG(ENV, update_every=500, verbose=1, **SMALL)
    m.learn(1000, log_interval=2, tb_log_name="run", reset_num_timesteps=False)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("steps 1000  updates 2")
    m.learn(500)
    assert m.num_timesteps == 1500
    m.learn(500, reset_num_timesteps=True)  # SB3's meaning: counts start again
    assert m.num_timesteps == 500 and m.episodes == len(m.recent_returns) <= 100
    m.close()


def _scalars(folder):
    """{tag: [(step, value)]} of the TensorBoard event files in ``folder`` (TFRecord
    framing read by hand; the Event protos by tensorboardX's own definitions)."""
    import os
    import struct
    from tensorboardX.proto import event_pb2
    out = {}
    for name in sorted(os.listdir(folder)):
        data = open(os.path.join(folder, name), "rb").read()
        at = 0
        while at < len(data):
            (n,) = struct.unpack_from("<Q", data, at)
            ev = event_pb2.Event.FromString(data[at + 12:at + 12 + n])
            at += 12 + n + 4
            for v in ev.summary.value:
                out.setdefault(v.tag, []).append((ev.step, v.simple_value))
    return {tag: sorted(values) for tag, values in out.items()}


def test_tensorboard_log_writes_sb3_tags(tmp_path):
    pytest.importorskip("tensorboardX")
    m = HDPG(ENV, update_every=500, tensorboard_log=str(tmp_path), **SMALL)
    m.learn(1000, tb_log_name="run")
    m.learn(500, tb_log_name="run")            # continues run_1
    m.learn(500, tb_log_name="run", reset_num_timesteps=True)  # a new run_2
    m.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run_1", "run_2"]
    s = _scalars(tmp_path / "run_1")
    assert [step for step, _ in s["rollout/ep_rew_mean"]] == [500, 1000, 1500]
    assert {"train/approx_kl", "train/clip_fraction", "train/std", "time/fps"} <= set(s)
    assert [step for step, _ in _scalars(tmp_path / "run_2")["train/std"]] == [500]


def test_tensorboard_log_without_a_writer_says_what_to_install(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.raises(ValueError, match="pip install 'hdpg\\[tensorboard\\]'"):
        HDPG(ENV, tensorboard_log="tb", **SMALL)


# ------------------------------------------------------------ with SB3 installed
KW = dict(dim=32, seed=0, update_every=500, minibatch_size=100, epochs=2, critic_epochs=2)


@needs_sb3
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


@needs_sb3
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


@needs_sb3
def test_an_sb3_callback_returning_false_stops_after_that_batch():
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAt(BaseCallback):
        def _on_step(self):
            return self.num_timesteps < 700

    model = HDPG(ENV, **KW)
    model.learn(5000, callback=StopAt())
    assert model.num_timesteps == 1000 and model.num_updates == 1  # batch 2 not trained on
    model.close()


@needs_sb3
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


@needs_sb3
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


def test_save_without_a_suffix_adds_zip_and_load_takes_either(tmp_path):
    """SB3's file names: save("final") writes final.zip; load("final") and
    load("final.zip") read it."""
    m = HDPG(ENV, update_every=500, **SMALL)
    m.save(tmp_path / "final")
    assert (tmp_path / "final.zip").is_file() and not (tmp_path / "final").exists()
    for name in ("final", "final.zip"):
        assert HDPG.load(tmp_path / name).dim == m.dim
    m.save(tmp_path / "model.npz")  # a suffix is kept as given
    assert (tmp_path / "model.npz").is_file()
    m.close()


@needs_sb3
def test_under_vecnormalize_the_logged_returns_are_the_monitors():
    """SB3 logs ep_rew_mean from the Monitor's episodes; so does HDPG (ep_info_buffer and
    mean_return_100), not from the normalised rewards it trains on."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize
    venv = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0))
    m = HDPG("MlpPolicy", venv, **KW)
    m.learn(2000)  # 1000 steps of each env: 5 episodes of 200 steps each
    monitor = sorted(r for rs in venv.env_method("get_episode_rewards") for r in rs)
    assert len(monitor) == 10
    assert sorted(ep["r"] for ep in m.ep_info_buffer) == pytest.approx(monitor)
    assert [ep["l"] for ep in m.ep_info_buffer] == [200] * 10
    assert m.mean_return_100 == pytest.approx(np.mean(monitor))
    assert m.mean_return_100 < -500  # Pendulum's own scale, not VecNormalize's
    venv.close()


# ------------------------------------------- SB3's habits, without SB3 installed
class StepLog(gym.Wrapper):
    """What the env gave, step by step: (action, obs after any reset, reward, done)."""

    def __init__(self, env):
        super().__init__(env)
        self.steps, self.pending = [], None

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        if self.pending is not None:  # the collector resets right after an episode's end
            self.steps[-1] = self.steps[-1][:1] + (obs,) + self.steps[-1][2:]
            self.pending = None
        return obs, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.steps.append((np.array(action), obs, r, term or trunc, term))
        self.pending = (term or trunc) or None
        return obs, r, term, trunc, info


class LocalsRecorder:
    """The calls SB3 makes on a callback, duck-typed, recording ``locals`` at each
    on_step (SB3Callback drives it as it drives an SB3 callback)."""

    def __init__(self):
        self.seen = []

    def init_callback(self, model):
        self.model = model

    def on_training_start(self, locals_, globals_):
        pass

    def on_rollout_start(self):
        pass

    def update_locals(self, locals_):
        self.locals = locals_

    def on_step(self):
        self.seen.append(dict(self.locals))
        return True

    def on_rollout_end(self):
        pass

    def on_training_end(self):
        pass


def test_an_sb3_callbacks_locals_hold_what_sb3s_collect_rollouts_puts_there():
    """rewards, dones, infos (a Monitor's "episode" at each end), new_obs (the reset
    observation after an end), the actions sent: step by step, what the env gave."""
    from hdpg.callbacks import SB3Callback
    env = StepLog(gym.make(ENV))
    model = HDPG(env, dim=32, seed=0, update_every=250, minibatch_size=50, epochs=1,
                 critic_epochs=1)
    rec = LocalsRecorder()
    model.learn(1000, callback=SB3Callback(rec))
    assert len(rec.seen) == len(env.steps) == 1000
    episode_return, episode_length, ends = 0.0, 0, 0
    for loc, (action, obs, r, done, term) in zip(rec.seen, env.steps):
        assert {"rewards", "dones", "infos", "new_obs", "actions", "clipped_actions", "values",
                "log_probs", "n_steps", "n_rollout_steps", "self", "env"} <= set(loc)
        assert loc["self"] is model and loc["n_rollout_steps"] == 250
        assert loc["rewards"].dtype == np.float32 and loc["rewards"].tolist() == [np.float32(r)]
        assert loc["dones"].tolist() == [done]
        np.testing.assert_array_equal(loc["clipped_actions"][0], action)
        np.testing.assert_array_equal(loc["new_obs"][0], obs)
        episode_return += r
        episode_length += 1
        if done:
            ends += 1
            ep = loc["infos"][0]["episode"]
            assert ep["l"] == episode_length and ep["r"] == pytest.approx(episode_return)
            assert loc["infos"][0]["TimeLimit.truncated"] == (not term)
            episode_return, episode_length = 0.0, 0
        else:
            assert loc["infos"] == [{}]
    assert ends > 5  # InvertedPendulum falls often while it learns
    assert [loc["n_steps"] for loc in rec.seen[:3]] == [1, 2, 3]
    model.close()


@pytest.mark.parametrize("policy", ["CnnPolicy", "MultiInputPolicy"])
def test_a_policy_hdpg_does_not_have_is_refused(policy):
    with pytest.raises(ValueError, match=f"{policy}.*one policy"):
        HDPG(policy, ENV, **SMALL)


@needs_sb3
def test_get_env_is_a_vec_env_and_sb3s_eval_callback_does_not_warn():
    import warnings

    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecEnv
    model = HDPG("MlpPolicy", gym.make(ENV), **KW)
    assert isinstance(model.get_env(), VecEnv) and model.get_env() is model.get_env()
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(1000, callback=EvalCallback(Monitor(gym.make(ENV)), eval_freq=500,
                                                n_eval_episodes=1))
    model.close()
