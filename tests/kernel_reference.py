"""Independent float64 NumPy reference of the kernel math (docs/algorithm.md), for tests.

Written from the spec, not from csrc: plain loops or direct formulas in
float64, no shared code with the kernels.
"""
import numpy as np

LOG_2PI = np.log(2 * np.pi)


def project(S, H, B):
    return S.astype(np.float64) @ H.astype(np.float64) + B.astype(np.float64)


def encode(S, H, B):
    P = project(S, H, B)
    return np.cos(P), np.sin(P)


def actor_mean(X, C):
    return X.astype(np.float64) @ C.astype(np.float64)


def critic_value(cos_P, sin_P, M_re, M_im):
    D = cos_P.shape[1]
    return (cos_P.astype(np.float64) @ M_re.astype(np.float64)
            + sin_P.astype(np.float64) @ M_im.astype(np.float64)) / D


def critic_update(cos_P, sin_P, M_re, M_im, targets, beta):
    """Paper eq. 6, one sample after another; returns the new (M_re, M_im)."""
    M_re, M_im = M_re.astype(np.float64), M_im.astype(np.float64)
    D = cos_P.shape[1]
    for i in range(cos_P.shape[0]):
        c, s = cos_P[i].astype(np.float64), sin_P[i].astype(np.float64)
        delta = targets[i] - (c @ M_re + s @ M_im) / D
        M_re = M_re + beta * delta * c
        M_im = M_im + beta * delta * s
    return M_re, M_im


def log_prob(actions, mu, sigma):
    z = (actions - mu) / sigma
    return (-0.5 * z * z - np.log(sigma) - 0.5 * LOG_2PI).sum(axis=1)


def policy_loss(X, actions, logp_old, adv, C, sigma, eps):
    """L = -(1/N) sum_t min(r A, clip(r, 1-eps, 1+eps) A) in float64."""
    X, actions, C, sigma = (np.asarray(a, np.float64) for a in (X, actions, C, sigma))
    r = np.exp(log_prob(actions, X @ C, sigma) - np.asarray(logp_old, np.float64))
    A = np.asarray(adv, np.float64)
    return -np.mean(np.minimum(r * A, np.clip(r, 1 - eps, 1 + eps) * A))


def policy_grad(X, actions, logp_old, adv, C, sigma, eps):
    """The contract's analytic gradient (docs/algorithm.md): (dL/dC, dL/dlog sigma, ratios)."""
    X, actions, C, sigma = (np.asarray(a, np.float64) for a in (X, actions, C, sigma))
    mu = X @ C
    r = np.exp(log_prob(actions, mu, sigma) - np.asarray(logp_old, np.float64))
    A = np.asarray(adv, np.float64)
    active = ~(((A > 0) & (r > 1 + eps)) | ((A < 0) & (r < 1 - eps)))
    w = active * A * r
    G = w[:, None] * (actions - mu) / sigma ** 2
    g_log_sigma = -np.mean(w[:, None] * ((actions - mu) ** 2 / sigma ** 2 - 1), axis=0)
    return -(X.T @ G) / X.shape[0], g_log_sigma, r


def act(obs, mean, inv_std, clip, H, B, C, M_re, M_im):
    s = np.clip((obs - mean.astype(np.float64)) * inv_std.astype(np.float64), -clip, clip)
    c, sn = encode(s, H, B)
    return s, c, sn, actor_mean(c, C), critic_value(c, sn, M_re, M_im)
