"""Linear Gaussian actor over X = cos P: μ = X·C, A ~ N(μ, diag σ²) (docs/algorithm.md).

``C`` (D x m) is zero-initialised and trained on the PPO clipped loss with the
analytic gradient of ``kernels.actor_grad`` (no autodiff), by Adam or plain
gradient descent on the loss (ascent on the objective), written here in NumPy.
σ is either scheduled by env steps (set before each batch) or a learned
state-independent log σ trained by its own Adam on ∂loss/∂log σ.
"""
import math

import numpy as np

from . import kernels

LOG_2PI = math.log(2.0 * math.pi)


class Adam:
    """Adam on one parameter array, updated in place (the state is saved with the model)."""

    def __init__(self, shape, dtype, beta1=0.9, beta2=0.999, eps=1e-8):
        self.m = np.zeros(shape, dtype, order="F")
        self.v = np.zeros(shape, dtype, order="F")
        self.t = 0
        self.beta1, self.beta2, self.eps = beta1, beta2, eps
        self._tmp = np.zeros(shape, dtype, order="F")

    def step(self, param, grad, lr):
        """param -= lr·m̂/(√v̂ + ε), the bias-corrected Adam step on the LOSS gradient."""
        self.t += 1
        b1, b2 = self.beta1, self.beta2
        self.m *= b1
        self.m += (1.0 - b1) * grad
        self.v *= b2
        np.multiply(grad, grad, out=self._tmp)
        self._tmp *= (1.0 - b2)
        self.v += self._tmp
        step = lr * math.sqrt(1.0 - b2 ** self.t) / (1.0 - b1 ** self.t)
        np.sqrt(self.v, out=self._tmp)
        self._tmp += self.eps
        np.divide(self.m, self._tmp, out=self._tmp)
        self._tmp *= step
        param -= self._tmp.astype(param.dtype, copy=False)


class Actor:
    """C, σ and their optimisers; see the module docstring."""

    def __init__(self, D, m, cfg):
        self.D, self.m = int(D), int(m)
        self.cfg = cfg
        # Fortran order: the kernels hold C as m model hypervectors (m x D rows),
        # which is this array's memory, so no call copies or transposes it.
        self.C = np.zeros((self.D, self.m), np.float32, order="F")
        self.log_sigma = np.full(self.m, math.log(cfg.sigma_init), np.float64)
        self.sigma32 = np.exp(self.log_sigma).astype(np.float32)
        b = (cfg.adam_beta1, cfg.adam_beta2, cfg.adam_eps)
        self.opt = Adam(self.C.shape, np.float32, *b)
        self.opt_sigma = Adam(self.m, np.float64, *b)
        self._grad = np.zeros_like(self.C)
        self._gls = np.zeros(self.m, np.float32)

    # ---- σ ---------------------------------------------------------------
    def set_sigma(self, sigma):
        """Set σ (scalar or (m,)), floored at sigma_min."""
        s = np.maximum(np.broadcast_to(np.asarray(sigma, np.float64), (self.m,)), self.cfg.sigma_min)
        self.log_sigma[:] = np.log(s)
        self.sigma32[:] = s

    def set_log_sigma(self, log_sigma):
        """Set log σ as it is (a loaded model: no floor applied)."""
        self.log_sigma[:] = log_sigma
        self.sigma32[:] = np.exp(self.log_sigma)

    def scheduled_sigma(self, steps):
        """σ₀·0.5^(steps/half_life), floored (the paper's annealing at a fixed rate)."""
        cfg = self.cfg
        if cfg.sigma_half_life <= 0:
            return cfg.sigma_init
        return max(cfg.sigma_min, cfg.sigma_init * 0.5 ** (steps / cfg.sigma_half_life))

    @property
    def sigma(self):
        return np.exp(self.log_sigma)

    def log_prob_of_noise(self, noise):
        """log p(μ + σ·ε) for standard-normal noise ε (N x m): no μ needed."""
        return (-0.5 * np.einsum("ij,ij->i", noise, noise)
                - self.log_sigma.sum() - 0.5 * self.m * LOG_2PI)

    def log_prob(self, X, actions):
        """log π(actions | X) under the current C and σ, per sample (float64)."""
        mu = kernels.actor_mean(X, self.C).astype(np.float64)
        z = (np.asarray(actions, np.float64) - mu) / self.sigma
        return -0.5 * (z * z).sum(axis=1) - self.log_sigma.sum() - 0.5 * self.m * LOG_2PI

    def begin_batch(self, buf, rng, steps):
        """σ for the batch (scheduled by ``steps``, or as learned), and the batch's
        pre-drawn noise σ·ε and its log-probabilities into ``buf``."""
        if self.cfg.sigma_mode == "schedule":
            self.set_sigma(self.scheduled_sigma(steps))
        eps = rng.standard_normal((buf.N, self.m))
        buf.logp[:] = self.log_prob_of_noise(eps)
        np.multiply(eps, self.sigma, out=eps)
        buf.noise[:] = eps

    # ---- update ------------------------------------------------------------
    def update(self, X, actions, logp_old, adv, rng, lr_factor=1.0):
        """Epochs x minibatches of the clipped objective on one batch.

        X (N x D), actions (N x m), logp_old (N), adv (N), all float32; the rate is
        lr·(σ/σ₀)^lr_sigma_power·``lr_factor`` (the annealing). Returns a
        dict of diagnostics (last loss, mean approx KL and clip fraction of the
        last epoch, epochs run).
        """
        cfg = self.cfg
        N = X.shape[0]
        n_mb = max(1, int(round(N / cfg.minibatch_size)))
        logp_new = np.empty(N, np.float32)
        logp_old64 = logp_old.astype(np.float64)
        sig_ratio = float(np.exp(self.log_sigma).mean()) / cfg.sigma_init
        lr = cfg.lr * sig_ratio ** cfg.lr_sigma_power * lr_factor
        learned = cfg.sigma_mode == "learned"
        log_floor = math.log(cfg.sigma_min)
        loss = 0.0
        epochs_run = 0
        kls, clips = [], []
        for _ in range(cfg.epochs):
            kls, clips = [], []
            for idx in np.array_split(rng.permutation(N).astype(np.int64), n_mb):
                k = idx.shape[0]
                lp = logp_new[:k]
                # rows=idx: the kernel reads the minibatch's rows in place (no gather).
                _, loss = kernels.actor_grad(
                    X, actions, logp_old, adv, self.C, self.sigma32, cfg.clip_eps,
                    grad_out=self._grad, logp_out=lp,
                    grad_log_sigma_out=self._gls if learned else None, rows=idx)
                lo = logp_old64[idx]
                logr = lp.astype(np.float64) - lo
                r = np.exp(logr)
                kls.append(float(np.mean((r - 1.0) - logr)))
                clips.append(float(np.mean(np.abs(r - 1.0) > cfg.clip_eps)))
                if cfg.optimizer == "adam":
                    self.opt.step(self.C, self._grad, lr)
                else:
                    self.C -= np.float32(lr) * self._grad
                if learned:
                    self.opt_sigma.step(self.log_sigma, self._gls.astype(np.float64), cfg.log_sigma_lr)
                    np.maximum(self.log_sigma, log_floor, out=self.log_sigma)
                    self.sigma32[:] = np.exp(self.log_sigma)
            epochs_run += 1
            if cfg.target_kl > 0 and np.mean(kls) > cfg.target_kl:
                break
        return {"loss": float(loss), "approx_kl": float(np.mean(kls)),
                "clip_frac": float(np.mean(clips)), "epochs": epochs_run, "lr": lr}
