"""A natural policy-gradient step for the linear Gaussian actor (``policy_step='natural'``).

For μ = X·C with a state-independent σ, the Fisher matrix of column j of C is
``E[x xᵀ]/σ_j²`` — one Gram matrix ``G = XᵀX/N`` (D x D, the batch's encodings) for
all m columns — and the KL between the old and the new policy, averaged over the
batch's states, is exactly quadratic in the step when σ does not change:

    KL(π_old || π_new) = ½ Σ_j Δc_jᵀ G Δc_j / σ_j².

The step (Kakade 2001; Rajeswaran et al. 2017, "Towards Generalization and
Simplicity in Continuous Control", do exactly this for linear and RBF policies):
g = ∇_C L, the loss gradient of ``kernels.actor_grad`` over the whole batch at the
collecting policy, where every ratio is 1, so that it is the plain policy gradient
``-(1/N)·Xᵀ[Â·(a-μ)/σ²]`` and the clip plays no part; d_j solves
``(G + λ·mean(diag G)·I) d_j = g_j`` (Cholesky, float64, once per batch); the
natural direction is ``Δc_j = -α·σ_j²·d_j``, with α chosen so that the KL above,
computed with the undamped G, equals ``radius`` (``target_kl_step``). With a
learned σ, log σ takes its natural step too: its Fisher block is 2·I and is
orthogonal to C's, so ``Δlog σ = -α·∂L/∂log σ / 2`` and the radius covers both
(then the KL is quadratic only to second order).
"""
import numpy as np

from . import kernels
from .actor import LOG_2PI
from .linalg import cho_solve, damped_cholesky, gram, mean_diag


def mean_kl(X, C_old, C_new, log_sigma_old, log_sigma_new):
    """Exact KL(π_old || π_new) of the Gaussian policies, averaged over the rows of X."""
    dC = np.asarray(C_new, np.float64) - np.asarray(C_old, np.float64)
    dmu = np.asarray(X, np.float64) @ dC
    so2 = np.exp(2.0 * np.asarray(log_sigma_old, np.float64))
    sn2 = np.exp(2.0 * np.asarray(log_sigma_new, np.float64))
    per_dim = (np.asarray(log_sigma_new) - np.asarray(log_sigma_old)
               + (so2 + np.mean(dmu ** 2, axis=0)) / (2.0 * sn2) - 0.5)
    return float(np.sum(per_dim))


def natural_step(actor, X, actions, logp_old, adv, radius, damping):
    """One natural step of ``actor`` (C, and log σ when learned) on the batch; returns the
    update's diagnostics, among them ``kl`` (exact, after the step) and
    ``kl_predicted`` (the quadratic form the step was normalised by)."""
    cfg = actor.cfg
    N = X.shape[0]
    learned = cfg.sigma_mode == "learned"
    C_old, log_sigma_old = actor.C.copy(), actor.log_sigma.copy()
    logp = np.empty(N, np.float32)
    _, loss = kernels.actor_grad(X, actions, logp_old, adv, actor.C, actor.sigma32,
                                 cfg.clip_eps, grad_out=actor._grad, logp_out=logp,
                                 grad_log_sigma_out=actor._gls if learned else None)
    g = actor._grad.astype(np.float64)
    G = gram(X) / N
    d = cho_solve(damped_cholesky(G, damping * mean_diag(G)), g)
    sig2 = np.exp(2.0 * actor.log_sigma)
    q = float(np.sum(sig2 * np.einsum("ij,ij->j", d, G @ d)))
    gls = actor._gls.astype(np.float64) if learned else np.zeros(actor.m)
    q += float(np.sum(gls ** 2)) / 2.0
    alpha = np.sqrt(2.0 * radius / q) if q > 0 else 0.0
    actor.C -= (alpha * sig2 * d).astype(np.float32)
    if learned:
        actor.log_sigma -= alpha * gls / 2.0
        np.maximum(actor.log_sigma, np.log(cfg.sigma_min), out=actor.log_sigma)
        actor.sigma32[:] = np.exp(actor.log_sigma)
    return dict(loss=float(loss), epochs=1, lr=float(alpha),
                kl_predicted=float(0.5 * alpha ** 2 * q),
                kl=mean_kl(X, C_old, actor.C, log_sigma_old, actor.log_sigma),
                **sample_kl(actor, X, actions, logp_old, cfg.clip_eps))


def sample_kl(actor, X, actions, logp_old, clip_eps):
    """approx_kl ((r-1) - log r, SB3's estimator) and clip_frac of the current policy on
    the batch's samples against their collecting policy."""
    mu = kernels.actor_mean(X, actor.C).astype(np.float64)
    z = (np.asarray(actions, np.float64) - mu) / actor.sigma
    logp = -0.5 * np.einsum("ij,ij->i", z, z) - actor.log_sigma.sum() - 0.5 * actor.m * LOG_2PI
    logr = logp - np.asarray(logp_old, np.float64)
    r = np.exp(logr)
    return dict(approx_kl=float(np.mean((r - 1.0) - logr)),
                clip_frac=float(np.mean(np.abs(r - 1.0) > clip_eps)))
