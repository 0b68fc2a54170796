"""State-dependent exploration over the actor's features (gSDE; Raffin et al. 2022,
"Smooth exploration for robotic reinforcement learning", SB3's ``use_sde``).

With ``sde_every = k`` the noise of step t is not drawn per step but is a linear
function of the features the actor reads, x_t = cos P_t::

    ε_t = θᵀ x_t / ‖x_t‖,   a_t = μ_t + σ ε_t,   θ (D x m) standard normal,

with a fresh θ per env every k steps of a batch (and at each batch's start). For a
θ drawn independently of x_t each ε_t is exactly N(0, I_m) (θᵀu for a unit vector
u), so the update's Gaussian probabilities are unchanged, as with coloured noise:
what changes is that the same state gets the same noise while θ is held, and nearby
states get nearby noise. (SB3's gSDE also learns the scale of each feature's noise;
here σ is the schedule's, and dividing by ‖x_t‖ keeps it the step's σ.)

:func:`sde_model` wraps a backend's bound model: its sampler first runs the model's
own step (the forward pass into the buffer, with zero pre-drawn noise), then
replaces the action by μ_t + σ ε_t, clips it, and writes the noise and its log-
probability into the buffer's rows. θ is drawn from the model's generator as the
batch goes, so a run is reproducible and an interrupted batch restores it.
"""
import numpy as np

from .forward import BoundModel

NO_SDE_IN_WORKERS = ("sde_every (state-dependent noise) is not available with --num-envs "
                     "worker processes; use a vector env, or one env")


def sde_model(bound, actor, rng, every):
    """``bound`` (hdpg.forward.BoundModel) whose sampler explores with state-dependent
    noise resampled every ``every`` steps (see the module docstring)."""
    inner = bound.sampler

    def sampler(buf, low, high, clipped, stride=1, offset=0):
        step = inner(buf, low, high, clipped, stride, offset)
        K, m, D = clipped.shape[0], actor.m, buf.D
        theta = np.empty((K, D, m), np.float32)
        sigma = actor.sigma  # float64, the batch's σ (set before the batch)
        log_norm = -actor.log_sigma.sum() - 0.5 * m * np.log(2.0 * np.pi)

        def sample(t, obs):
            if t % every == 0:
                theta[:] = rng.standard_normal((K, D, m))
            step(t, obs)  # the forward pass; buf.noise holds zeros, so actions = μ
            r = slice(t * stride + offset, t * stride + offset + K)
            x = buf.cos[r].astype(np.float64)
            eps = np.einsum("kd,kdm->km", x, theta) / np.linalg.norm(x, axis=1)[:, None]
            noise = (eps * sigma).astype(np.float32)
            buf.noise[r] = noise
            np.add(buf.mu[r], noise, out=buf.actions[r])
            np.clip(buf.actions[r], low, high, out=clipped)
            buf.logp[r] = -0.5 * np.einsum("km,km->k", eps, eps) + log_norm
        return sample
    return BoundModel(bound.forward, bound.arrays, sampler)
