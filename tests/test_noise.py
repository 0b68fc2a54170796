"""The batch's exploration noise (hdpg/actor.py): white by default, drawn as it always
was; coloured (``noise_color`` = β > 0) with every step's ε exactly N(0, 1), the
autocorrelation of a 1/f^β spectrum, and the rows of K envs kept apart."""
import numpy as np
import pytest

from hdpg import HDPG, HDPGConfig, kernels
from hdpg.actor import LOG_2PI, Actor, colored_normal
from hdpg.rollout import RolloutBuffer
from toy_envs import SMALL, toy

kernels.set_num_threads(1)


def reference_autocorrelation(beta, T):
    """ρ(τ), τ = 0..T-1, of the periodic process with spectrum 1/f^β (f = 0 read as
    1/T), in float64 from the Wiener-Khinchin sum over the T complex frequencies:
    ρ(τ) ∝ Σ_j P(j) cos(2π j τ / T), P(j) = P(T - j), the Nyquist and DC terms real."""
    j = np.arange(T)
    fj = np.minimum(j, T - j) / T
    fj[0] = 1.0 / T
    power = fj ** -beta
    # a real coefficient (DC, Nyquist) has half the variance of a complex one's two
    # parts together: E|X|² = s² for those, 2 s² for the others
    power = power * np.where((j == 0) | ((T % 2 == 0) & (j == T // 2)), 0.5, 1.0)
    tau = np.arange(T)
    rho = np.cos(2 * np.pi * np.outer(tau, j) / T) @ power
    return rho / rho[0]


@pytest.mark.parametrize("beta", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("T", [128, 127])
def test_colored_noise_is_standard_normal_with_the_spectrum_s_autocorrelation(beta, T):
    n = 8000
    x = colored_normal(beta, T, n, np.random.default_rng(1))
    assert x.shape == (T, n) and x.dtype == np.float64
    var_t = x.var(axis=1)             # each step's variance over n sequences
    se = np.sqrt(2.0 / n)             # of a sample variance of N(0, 1)
    assert abs(var_t.mean() - 1.0) < 4 * se
    assert np.all(np.abs(var_t - 1.0) < 5 * se)
    rho = reference_autocorrelation(beta, T)
    for tau in (1, 2, 5, 17, T // 2):
        sample = np.mean(x * np.roll(x, -tau, axis=0)) / x.var()
        assert abs(sample - rho[tau]) < 4 / np.sqrt(n), (tau, sample, rho[tau])


def test_colored_noise_spectrum_slope():
    T, n, beta = 1024, 400, 1.0
    x = colored_normal(beta, T, n, np.random.default_rng(2))
    power = (np.abs(np.fft.rfft(x, axis=0)) ** 2).mean(axis=1)[1:-1]
    f = np.fft.rfftfreq(T)[1:-1]
    slope = np.polyfit(np.log(f), np.log(power), 1)[0]
    assert abs(slope + beta) < 0.05


def _buffer(T, K, m=3):
    return RolloutBuffer(T, K, n=2, m=m, D=4)


def test_white_noise_is_the_plain_draw():
    cfg = HDPGConfig().validate()
    actor, buf = Actor(4, 3, cfg), _buffer(50, 2)
    actor.draw_noise(buf, np.random.default_rng(7))
    eps = np.random.default_rng(7).standard_normal((100, 3))
    np.testing.assert_array_equal(buf.noise, (eps * actor.sigma).astype(np.float32))
    np.testing.assert_array_equal(buf.logp, actor.log_prob_of_noise(eps).astype(np.float32))


def test_colored_noise_rows_are_env_columns_and_log_probs_are_the_marginal():
    T, K, beta = 100, 400, 1.0
    cfg = HDPGConfig(noise_color=beta, sigma_init=0.4).validate()
    actor, buf = Actor(4, 3, cfg), _buffer(T, K)
    actor.draw_noise(buf, np.random.default_rng(3))
    eps = buf.noise.astype(np.float64) / actor.sigma
    logp = -0.5 * (eps ** 2).sum(axis=1) - 3 * np.log(0.4) - 1.5 * LOG_2PI
    np.testing.assert_allclose(buf.logp, logp, rtol=1e-5, atol=1e-4)
    by_env = eps.reshape(T, K, 3)  # rows t*K + k
    lag1 = np.mean(by_env[1:] * by_env[:-1])
    across = np.mean(by_env[:, 0::2] * by_env[:, 1::2])
    rho1 = reference_autocorrelation(beta, T)[1]
    assert rho1 > 0.5
    assert abs(lag1 - rho1) < 0.05   # one env's steps follow the spectrum
    assert abs(across) < 0.05        # two envs' steps are independent draws


def test_colored_noise_trains_reproducibly_and_differs_from_white():
    def train(**kw):
        return HDPG(toy(max_steps=40), seed=0, **SMALL, **kw).learn(1200)
    a, b = train(noise_color=0.5), train(noise_color=0.5)
    np.testing.assert_array_equal(a.actor.C, b.actor.C)
    assert not np.array_equal(a.actor.C, train().actor.C)


@pytest.mark.parametrize("bad", [-0.1, 2.5, float("nan"), float("inf"), True])
def test_noise_color_domain(bad):
    with pytest.raises(ValueError, match="noise_color"):
        HDPGConfig(noise_color=bad).validate()
