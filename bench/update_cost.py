"""Time per update of the critic (paper eq. 6) and the actor (Adam on the clipped
loss), at N = 3000 (docs/algorithm.md).

    OPENBLAS_NUM_THREADS=1 python bench/update_cost.py --dim 1000 1500

The encodings are of random normalised observations (n = 17, m = 6: Walker2d's and
HalfCheetah's sizes); the costs do not depend on the data. Each is the median of
``--repeat`` runs, single-threaded kernels. Also checks each result is finite, so a
broken kernel does not time well.
"""
import argparse
import statistics
import time

import numpy as np

from hdpg import HDPGConfig, kernels
from hdpg.actor import Actor
from hdpg.critic import Critic


def batch(N, n, m, D, rng):
    S = rng.standard_normal((N, n)).astype(np.float32)
    H = (rng.standard_normal((n, D)) / 3).astype(np.float32)
    B = rng.uniform(0, 2 * np.pi, D).astype(np.float32)
    c, s = kernels.encode(S, H, B)
    actions = rng.standard_normal((N, m)).astype(np.float32) * 0.6
    logp = (-0.5 * np.sum((actions / 0.6) ** 2, 1) - m * np.log(0.6)
            - 0.5 * m * np.log(2 * np.pi)).astype(np.float32)
    return c, s, rng.normal(50, 20, N), actions, logp, rng.standard_normal(N).astype(np.float32)


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", default=[1000, 1500])
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    kernels.set_num_threads(1)
    N, n, m = 3000, 17, 6
    cfg = HDPGConfig().validate()
    for D in a.dim:
        rng = np.random.default_rng(0)
        c, s, R, actions, logp, adv = batch(N, n, m, D, rng)
        critic = Critic(D)
        plan = Critic.plan(N, cfg.critic_epochs, rng)
        t_eq6, _ = timed(lambda: critic.update(c, s, R.astype(np.float32), 0.05, plan), a.repeat)
        assert np.all(np.isfinite(critic.M_re))
        actor = Actor(D, m, cfg)
        t_adam, _ = timed(lambda: actor.update(c, actions, logp, adv, rng), a.repeat)
        assert np.all(np.isfinite(actor.C))
        print(f"D={D} N={N}: critic eq6 ({cfg.critic_epochs} epochs) {t_eq6:.3f} s; "
              f"actor adam ({cfg.epochs} epochs x 12) {t_adam:.3f} s")


if __name__ == "__main__":
    main()
