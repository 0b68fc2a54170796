"""The one real learning test (issue 3): InvertedPendulum-v4, D = 256, 60k steps,
ten deterministic evaluation episodes average >= 950 of 1000, in under 2 minutes.
(It takes a few seconds on this machine: the whole run is ~3 s of training.)"""
import time

import gymnasium as gym
import numpy as np

from hdpg import HDPG, kernels


def test_inverted_pendulum_learns():
    kernels.set_num_threads(1)
    t0 = time.perf_counter()
    model = HDPG("InvertedPendulum-v4", dim=256, seed=0)
    model.learn(60_000)
    model.close()
    env = gym.make("InvertedPendulum-v4")
    returns = []
    for i in range(10):
        obs, _ = env.reset(seed=1000 + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = env.step(action)
            total += r
            done = term or trunc
        returns.append(total)
    env.close()
    elapsed = time.perf_counter() - t0
    assert np.mean(returns) >= 950, returns
    assert elapsed < 120, elapsed
