"""Linear Gaussian actor over X = cos P: μ = X·C, A ~ N(μ, diag σ²) (docs/algorithm.md).

``C`` (D x m) is zero-initialised and trained on the PPO clipped loss with the
analytic gradient of ``kernels.actor_grad`` (no autodiff), by Adam or plain
gradient descent, in C (csrc/learn.c, through hdpg/update.py); this class holds
the arrays that update writes in place: C, Adam's moments and step counts, log σ.
σ is either scheduled by env steps (set before each batch by the learner) or a
learned state-independent log σ trained by its own Adam on ∂loss/∂log σ.
"""
import math

import numpy as np

LOG_2PI = math.log(2.0 * math.pi)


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
        # Adam's moments of C (the same layout) and of log σ, and its two step counts.
        self.adam_m = np.zeros_like(self.C)
        self.adam_v = np.zeros_like(self.C)
        self.sigma_m = np.zeros(self.m, np.float64)
        self.sigma_v = np.zeros(self.m, np.float64)
        self.adam_steps = np.zeros(2, np.int64)

    # ---- σ ---------------------------------------------------------------
    def set_log_sigma(self, log_sigma):
        """Set log σ as it is (a loaded model: no floor applied)."""
        self.log_sigma[:] = log_sigma
        self.sigma32[:] = np.exp(self.log_sigma)

    @property
    def sigma(self):
        return np.exp(self.log_sigma)

    def log_prob_of_noise(self, noise):
        """log p(μ + σ·ε) for standard-normal noise ε (N x m): no μ needed."""
        return (-0.5 * np.einsum("ij,ij->i", noise, noise)
                - self.log_sigma.sum() - 0.5 * self.m * LOG_2PI)

    def draw_noise(self, buf, rng):
        """The batch's pre-drawn noise σ·ε and its log-probabilities into ``buf``
        (σ as the learner set it for this batch): white, or coloured over each env's
        steps (``noise_color``), every ε_t standard normal either way."""
        beta = self.cfg.noise_color
        if beta == 0:
            eps = rng.standard_normal((buf.N, self.m))
        else:  # rows t*K + k: env k's steps are column k of a (T, K, m) array
            eps = colored_normal(beta, buf.T, buf.K * self.m, rng).reshape(buf.N, self.m)
        buf.logp[:] = self.log_prob_of_noise(eps)
        np.multiply(eps, self.sigma, out=eps)
        buf.noise[:] = eps


def colored_normal(beta, T, n, rng):
    """n independent Gaussian sequences of length T with power spectrum 1/f^β, as a
    (T, n) float64 array whose every entry is exactly N(0, 1).

    Each sequence is the inverse real FFT of independent complex Gaussian
    coefficients of amplitude f^(-β/2) (Timmer & König 1995), the lowest
    frequency standing for f = 0. Every entry is then the same linear combination
    of independent Gaussians, so its variance is the same at every t; dividing by
    its square root makes each ε_t standard normal. β = 0 is white but for the
    DC and Nyquist terms' share (use a plain draw for that).
    """
    f = np.fft.rfftfreq(T)
    f[0] = 1.0 / T
    amp = f ** (-0.5 * beta)
    re, im = rng.standard_normal((2, n, f.size))
    im[:, 0] = 0.0                  # the DC term is real
    weight = np.full(f.size, 4.0)   # x_t = (X_0 + 2 Σ Re(X_k e^{iωt}) + X_{T/2}(-1)^t) / T
    weight[0] = 1.0
    if T % 2 == 0 and T > 1:
        im[:, -1] = 0.0             # so is the Nyquist term
        weight[-1] = 1.0
    x = np.fft.irfft(amp * (re + 1j * im), n=T, axis=1)
    x /= np.sqrt(np.dot(weight, amp * amp)) / T
    return np.ascontiguousarray(x.T)
