"""Time of one update (the C learner, csrc/learn.c) at N = 3000, by phase, and per env step.

    python bench/update_cost.py --dim 1000 1500 [--precision int16] [--simd avx2]

The batch is random (n = 17, m = 6: Walker2d's and HalfCheetah's sizes; the
encodings are of random normalised observations, episodes end now and then); the
costs do not depend on the data. Each figure is the median of ``--repeat``
updates with one kernel thread and the critic in this thread (``parallel_update``
off: one core). Every update is checked to leave a finite model, so a broken
learner does not time well.
"""
import argparse
import statistics
from types import SimpleNamespace

import numpy as np

from hdpg import HDPGConfig, _learn, kernels


def batch(T, K, n, m, D, rng):
    N = T * K
    S = rng.standard_normal((N, n)).astype(np.float32)
    H = (rng.standard_normal((n, D)) / 3).astype(np.float32)
    B = rng.uniform(0, 2 * np.pi, D).astype(np.float32)
    c, s = kernels.encode(S, H, B)
    actions = rng.standard_normal((N, m)).astype(np.float32) * 0.6
    logp = (-0.5 * np.sum((actions / 0.6) ** 2, 1) - m * np.log(0.6)
            - 0.5 * m * np.log(2 * np.pi)).astype(np.float32)
    term = rng.random((T, K)) < 1e-3
    return SimpleNamespace(T=T, K=K, cos=c, sin=s, actions=actions, logp=logp,
                           values=rng.standard_normal(N).astype(np.float32),
                           rewards=rng.normal(1, 1, (T, K)), terminated=term,
                           truncated=np.zeros((T, K), bool), trunc_values=np.zeros((T, K)),
                           last_values=np.zeros(K), raw_obs=S.astype(np.float64), merged_rows=0)


def state(cfg, n, m, D, K):
    st = dict(Ct=np.zeros((m, D), np.float32), adam_m=np.zeros((m, D), np.float32),
              adam_v=np.zeros((m, D), np.float32), log_sigma=np.full(m, np.log(0.6)),
              sigma=np.full(m, 0.6, np.float32), sigma_m=np.zeros(m), sigma_v=np.zeros(m),
              steps=np.zeros(2, np.int64), obs_mean=np.zeros(n), obs_var=np.ones(n),
              obs_count=np.zeros(1), obs_mean32=np.zeros(n, np.float32),
              obs_inv_std32=np.ones(n, np.float32), ret_running=np.zeros(K),
              ret_stats=np.array([0.0, 1.0, 0.0]), rng=np.array([1, 0], np.uint64))
    if cfg.precision == "int16":
        st.update(W_re=np.zeros(D, np.int32), W_im=np.zeros(D, np.int32))
    else:
        st.update(M_re=np.zeros(D, np.float32), M_im=np.zeros(D, np.float32))
    return st


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dim", type=int, nargs="+", default=[1000, 1500])
    p.add_argument("--precision", default="float32", choices=["float32", "int16"])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--simd", default=None, help="force a SIMD path (default, avx2, avx512)")
    a = p.parse_args()
    kernels.set_num_threads(1)
    if a.simd:
        kernels.set_simd_path(a.simd)
    T, K, n, m = 3000, 1, 17, 6
    cfg = HDPGConfig(precision=a.precision).validate()
    print(f"# SIMD path {kernels.simd_path()}, one thread, N = {T * K}, n = {n}, m = {m}, "
          f"{a.precision}; medians of {a.repeat} updates")
    for D in a.dim:
        rng = np.random.default_rng(0)
        b, st = batch(T, K, n, m, D, rng), state(cfg, n, m, D, K)
        learner = _learn.Learner(cfg, n, m, D, K, T)
        runs = [learner.update(st, b, 0.0) for _ in range(a.repeat)]
        assert all(np.all(np.isfinite(v)) for v in st.values() if v.dtype.kind == "f")
        med = {k: statistics.median(r[k] for r in runs)
               for k in ("returns_s", "actor_s", "critic_s", "update_s")}
        per_step_us = med["update_s"] / (T * K) * 1e6
        print(f"D={D}: update {med['update_s'] * 1e3:.1f} ms = {per_step_us:.2f}"
              f" us per env step (returns {med['returns_s'] * 1e3:.2f} ms, actor "
              f"{cfg.epochs} epochs {med['actor_s'] * 1e3:.1f} ms, critic {cfg.critic_epochs} "
              f"epochs {med['critic_s'] * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
