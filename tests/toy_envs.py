"""Small envs and helpers shared by the tests of the agent, the collectors, training and
the model file: a toy env with every kind of episode end, and one batch collected
without an update."""
import gymnasium as gym
import numpy as np

from hdpg import training
from hdpg.update import make_learner

# A model small enough that a batch and its update take milliseconds.
SMALL = dict(dim=64, update_every=200, minibatch_size=50, epochs=2, critic_epochs=2)


class ToyEnv(gym.Env):
    """3-D observations, 2-D actions; terminates after `terminate_at` steps (if set);
    returns a NaN observation at step `nan_at` (if set)."""

    def __init__(self, terminate_at=None, nan_at=None, truncate_at=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.terminate_at, self.nan_at, self.truncate_at = terminate_at, nan_at, truncate_at
        self.total = 0
        self.finals = []  # observations returned with truncated=True

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.x = self.np_random.standard_normal(3)
        return self.x.copy(), {}

    def step(self, action):
        self.t += 1
        self.total += 1
        a = np.asarray(action, np.float64)
        assert np.all(np.abs(a) <= 1.0), "the env must receive clipped actions"
        self.x = 0.9 * self.x + 0.1 * np.array([a[0], a[1], a[0] * a[1]])
        obs = self.x.copy()
        if self.nan_at is not None and self.total >= self.nan_at:
            obs[1] = np.nan
        term = self.terminate_at is not None and self.t >= self.terminate_at
        trunc = self.truncate_at is not None and self.t >= self.truncate_at
        if trunc:
            self.finals.append(obs.copy())
        return obs, float(1.0 - a @ a), term, trunc, {}


def toy(max_steps=None, **kw):
    env = ToyEnv(**kw)
    return gym.wrappers.TimeLimit(env, max_steps) if max_steps else env


class Pendulumish(gym.Env):
    """4-D observations, 2-D actions, rewards of a few hundred (so that scaling matters),
    episodes that terminate after 25 steps or are truncated by a TimeLimit."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, self.np_random.standard_normal(4)
        return self.x.copy(), {}

    def step(self, action):
        self.t += 1
        a = np.asarray(action, np.float64)
        self.x = 0.9 * self.x + 0.1 * np.array([a[0], a[1], a[0] * a[1], a[0] - a[1]])
        return self.x.copy(), float(300.0 - 100.0 * (a - self.x[:2]) @ (a - self.x[:2])), \
            self.t >= 25 and self.x[0] > 0, False, {}


def pendulumish():
    return gym.wrappers.TimeLimit(Pendulumish(), 40)


def collect_batch(model):
    """One more batch into the model's buffer, without an update (hdpg.training's
    collect step, without its counting)."""
    buf = model.collector.buffer
    training.start_batch(model, make_learner(model, buf.T), buf)
    assert model.collector.collect(buf, model.bound(), [False]) is not None
    return buf
