"""A digest of every float32 kernel's output bits, to prove a kernel change changed no bit.

    python bench/kernel_digest.py > /tmp/before.txt      # on the old build
    python bench/kernel_digest.py | diff /tmp/before.txt -  # on the new one

One line per (kernel, shape): the SHA-256 of the raw bytes of its outputs, on
seeded inputs. The shapes cover every register block width (m = 1..17), D not
a multiple of the lanes (the partial blocks), minibatch rows, and N on both
sides of the OpenMP and the single-thread thresholds. The SIMD path that ran is
the first line (HDPG_SIMD chooses it, see hdpg.kernels.simd_path).
"""
import hashlib
import sys

import numpy as np

from hdpg import kernels as K

SHAPES = [(1, 3, 16, 1), (5, 7, 33, 2), (16, 17, 100, 3), (7, 5, 250, 4), (40, 11, 511, 5),
          (250, 17, 1500, 6), (64, 9, 1000, 7), (33, 13, 257, 8), (20, 4, 300, 9),
          (9, 6, 129, 13), (300, 17, 1000, 6), (12, 3, 48, 17)]


def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def lines():
    path = getattr(K, "simd_path", lambda: "(no simd_path: old build)")()
    out = [f"# simd path {path}"]
    for N, n, D, m in SHAPES:
        rng = np.random.default_rng(N * 1000 + D + m)
        f = np.float32
        S = np.clip(rng.standard_normal((N, n)), -10, 10).astype(f)
        H = (rng.standard_normal((n, D)) / 3).astype(f)
        B = rng.uniform(0, 2 * np.pi, D).astype(f)
        C = np.asfortranarray((rng.standard_normal((D, m)) * 0.05).astype(f))
        Mr = (rng.standard_normal(D)).astype(f)
        Mi = (rng.standard_normal(D)).astype(f)
        key = f"N={N} n={n} D={D} m={m}"
        out.append(f"project {key} {digest(K.project(S, H, B))}")
        c, s = K.encode(S, H, B)
        out.append(f"encode {key} {digest(c, s)}")
        out.append(f"sincos {key} {digest(*K.sincos(S.ravel() * 7))}")
        mu = K.actor_mean(c, C)
        out.append(f"actor_mean {key} {digest(mu)}")
        out.append(f"critic_value {key} {digest(K.critic_value(c, s, Mr, Mi))}")
        mr, mi = Mr.copy(), Mi.copy()
        tg = rng.standard_normal(N).astype(f)
        K.critic_update(c, s, mr, mi, tg, 0.05)
        rows = rng.integers(0, N, size=max(1, N // 2)).astype(np.int64)
        K.critic_update(c, s, mr, mi, tg, 0.3, rows=rows)
        out.append(f"critic_update {key} {digest(mr, mi)}")
        sigma = rng.uniform(0.2, 0.8, m).astype(f)
        a = (mu + sigma * rng.standard_normal((N, m))).astype(f)
        lp = (-0.5 * (((a - mu) / sigma) ** 2).sum(1) - np.log(sigma).sum()
              - 0.5 * m * np.log(2 * np.pi) + rng.normal(0, 0.2, N)).astype(f)
        adv = rng.standard_normal(N).astype(f)
        for tag, r in (("all", None), ("rows", rows)):
            T = N if r is None else len(r)
            lpo, gls = np.empty(T, f), np.empty(m, f)
            g, loss = K.actor_grad(c, a, lp, adv, C, sigma, 0.2, logp_out=lpo,
                                   grad_log_sigma_out=gls, rows=r)
            out.append(f"actor_grad[{tag}] {key} {digest(g, np.float64(loss), lpo, gls)}")
        Kn = min(N, 3)
        obs = rng.standard_normal((Kn, n)) * 2
        outs = [np.empty((Kn, n), f), np.empty((Kn, D), f), np.empty((Kn, D), f),
                np.empty((Kn, m), f), np.empty(Kn, f)]
        K.act(obs, np.zeros(n, f), np.ones(n, f) * 0.7, 10.0, H, B, C, Mr, Mi, *outs)
        out.append(f"act {key} {digest(*outs)}")
    return out


if __name__ == "__main__":
    print("\n".join(lines()))
    sys.exit(0)
