"""The trainer's own cost per env step while collecting, without a simulator.

    python bench/hot_path.py [--dim 1500] [--obs-dim 17] [--act-dim 6] [--precision float32]

A null env (constant observation, no episode end; its ``step`` costs a few
hundred ns) stands in for the simulator, so what is timed is the step loop of
hdpg/collect.py: copy the observation, the fused forward pass, the noise, the
clip, the env call, the reward. Reports the best of ``--repeats`` batches, in µs
per step, beside the null env stepped alone with the same pre-drawn actions.
"""
import argparse
import time

import gymnasium as gym
import numpy as np

from hdpg import HDPG, kernels, training
from hdpg.update import make_learner


class NullEnv(gym.Env):
    def __init__(self, n, m):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (m,), np.float32)
        self.obs = np.zeros(n)

    def reset(self, seed=None, options=None):
        return self.obs, {}

    def step(self, action):
        return self.obs, 0.0, False, False, {}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, default=1500)
    p.add_argument("--obs-dim", type=int, default=17)
    p.add_argument("--act-dim", type=int, default=6)
    p.add_argument("--precision", default="float32", choices=["float32", "int16"])
    p.add_argument("--batch", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=15)
    a = p.parse_args()
    kernels.set_num_threads(1)
    env = NullEnv(a.obs_dim, a.act_dim)
    model = HDPG(env, seed=0, dim=a.dim, update_every=a.batch, precision=a.precision)
    model.learn(a.batch)  # a trained-once model, buffers allocated
    buf = model.collector.buffer
    learner = make_learner(model, buf.T)
    best = float("inf")
    for _ in range(a.repeats):
        training.start_batch(model, learner, buf)
        t = time.perf_counter()
        model.collector.collect(buf, model.bound(), [False])
        best = min(best, time.perf_counter() - t)
    actions = np.zeros((a.batch, a.act_dim), np.float32)
    bare = float("inf")
    for _ in range(a.repeats):
        t = time.perf_counter()
        for act in actions:
            env.step(act)
        bare = min(bare, time.perf_counter() - t)
    print(f"D={a.dim} n={a.obs_dim} m={a.act_dim} {a.precision}: collection "
          f"{best / a.batch * 1e6:.2f} us/step, of which the null env "
          f"{bare / a.batch * 1e6:.2f} us/step")


if __name__ == "__main__":
    main()
