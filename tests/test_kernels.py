"""The float32 kernels against the independent float64 reference (kernel_reference.py).

Tolerances are float32 rounding bounds, derived per kernel: a sum of k
float32 products has |error| <= k * 2^-24 * sum|terms| (Higham's gamma_k);
cos/sin add their own 3e-7.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kernel_reference as ref
from hdpg import kernels as K

EPS32 = 2.0 ** -24
F32 = np.float32


def make(N, n, D, m, seed=0, sigma=0.5):
    """A batch shaped like training data: normalised obs, H ~ N(0, 1/9), a small C."""
    rng = np.random.default_rng(seed)
    S = np.clip(rng.standard_normal((N, n)) * 2, -10, 10).astype(F32)
    H = (rng.standard_normal((n, D)) / 3).astype(F32)
    B = rng.uniform(0, 2 * np.pi, D).astype(F32)
    C = np.asfortranarray((rng.standard_normal((D, m)) * 0.05).astype(F32))
    M_re = (rng.standard_normal(D) * 5).astype(F32)
    M_im = (rng.standard_normal(D) * 5).astype(F32)
    return dict(rng=rng, S=S, H=H, B=B, C=C, M_re=M_re, M_im=M_im,
                sigma=np.full(m, sigma, F32) * rng.uniform(0.5, 1.5, m).astype(F32))


def project_bound(S, H, B):
    n = S.shape[1]
    mag = np.abs(B).astype(np.float64) + np.abs(S).astype(np.float64) @ np.abs(H).astype(np.float64)
    return (n + 1) * EPS32 * mag


def dot_bound(X, Y):
    """gamma_D bound of float32 dot products X @ Y (rows of X with columns of Y)."""
    return X.shape[1] * EPS32 * (np.abs(X).astype(np.float64) @ np.abs(Y).astype(np.float64))


def ppo_batch(N, D, m, seed=0, eps=0.2, margin=2e-3):
    """X, actions, logp_old, adv, C, sigma where ratios fall on both sides of the
    clip range, none within `margin` of 1 +- eps (so float32 and float64 agree
    on which samples are clipped)."""
    p = make(N, 3, D, m, seed)
    rng = p["rng"]
    X, _ = K.encode(p["S"], p["H"], p["B"])
    mu = ref.actor_mean(X, p["C"])
    actions = (mu + p["sigma"] * rng.standard_normal((N, m))).astype(F32)
    logp_new = ref.log_prob(actions.astype(np.float64), mu, p["sigma"].astype(np.float64))
    log_r = rng.uniform(-0.6, 0.6, N)
    r = np.exp(log_r)
    for bound in (1 - eps, 1 + eps):
        near = np.abs(r - bound) < margin
        log_r[near] += 3 * margin
    logp_old = (logp_new - log_r).astype(F32)
    adv = rng.standard_normal(N).astype(F32)
    return X, actions, logp_old, adv, p["C"], p["sigma"]


# ---- each kernel against the reference --------------------------------------------

@pytest.mark.parametrize("N,n,D", [(1, 1, 1), (1, 17, 1500), (7, 5, 33), (64, 17, 1000)])
def test_project_and_encode(N, n, D):
    p = make(N, n, D, 1)
    P = K.project(p["S"], p["H"], p["B"])
    P_ref = ref.project(p["S"], p["H"], p["B"])
    bound = project_bound(p["S"], p["H"], p["B"])
    assert np.all(np.abs(P - P_ref) <= bound)
    c, s = K.encode(p["S"], p["H"], p["B"])
    assert np.all(np.abs(c - np.cos(P_ref)) <= bound + 3e-7)
    assert np.all(np.abs(s - np.sin(P_ref)) <= bound + 3e-7)
    # The fused encoder is the projection followed by the kernels' sincos, exactly.
    for row in range(N):
        cr, sr = K.sincos(P[row])
        np.testing.assert_array_equal(c[row], cr)
        np.testing.assert_array_equal(s[row], sr)


def test_sincos_accuracy_over_a_wide_range():
    x = np.linspace(-2000.0, 2000.0, 400_001).astype(F32)
    c, s = K.sincos(x)
    x64 = x.astype(np.float64)
    assert np.abs(c - np.cos(x64)).max() < 3e-7
    assert np.abs(s - np.sin(x64)).max() < 3e-7
    edges = np.array([0.0, -0.0, np.pi, -np.pi, np.pi / 2, -np.pi / 2, 2 * np.pi, 1e-30], F32)
    c, s = K.sincos(edges)
    assert np.abs(c - np.cos(edges.astype(np.float64))).max() < 3e-7
    assert np.abs(s - np.sin(edges.astype(np.float64))).max() < 3e-7


@pytest.mark.parametrize("N,D,m", [(1, 1, 1), (1, 1500, 6), (5, 17, 3), (300, 1000, 6)])
def test_actor_mean(N, D, m):
    p = make(N, 4, D, m)
    X, _ = K.encode(p["S"], p["H"], p["B"])
    mu = K.actor_mean(X, p["C"])
    assert mu.shape == (N, m) and mu.dtype == F32
    assert np.all(np.abs(mu - ref.actor_mean(X, p["C"])) <= dot_bound(X, p["C"]))
    # A C-ordered model gives the same numbers (through a transposed copy).
    np.testing.assert_array_equal(K.actor_mean(X, np.ascontiguousarray(p["C"])), mu)


@pytest.mark.parametrize("N,D", [(1, 1), (1, 1500), (9, 31), (500, 1000)])
def test_critic_value(N, D):
    p = make(N, 4, D, 1)
    c, s = K.encode(p["S"], p["H"], p["B"])
    V = K.critic_value(c, s, p["M_re"], p["M_im"])
    bound = (dot_bound(c, p["M_re"][:, None]) + dot_bound(s, p["M_im"][:, None]))[:, 0] * 2 / D
    assert np.all(np.abs(V - ref.critic_value(c, s, p["M_re"], p["M_im"])) <= bound + 1e-7)


@pytest.mark.parametrize("N,D", [(1, 1), (1, 1500), (40, 33), (200, 1000)])
def test_critic_update_is_eq6_in_order(N, D):
    p = make(N, 4, D, 1)
    c, s = K.encode(p["S"], p["H"], p["B"])
    targets = (p["rng"].standard_normal(N) * 50).astype(F32)
    M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
    K.critic_update(c, s, M_re, M_im, targets, 0.05)
    R_re, R_im = ref.critic_update(c, s, p["M_re"], p["M_im"], targets, 0.05)
    scale = np.abs(R_re).max() + np.abs(R_im).max()
    assert np.abs(M_re - R_re).max() <= 1e-5 * scale
    assert np.abs(M_im - R_im).max() <= 1e-5 * scale
    # Order matters: the reversed order gives another model (for N > 1).
    if N > 1:
        X_re, _ = ref.critic_update(c[::-1], s[::-1], p["M_re"], p["M_im"], targets[::-1], 0.05)
        assert np.abs(X_re - R_re).max() > 100 * np.abs(M_re - R_re).max()


def test_critic_update_beta_one_reaches_target():
    """|e^{iP}|^2 = 1 per component, so beta = 1 puts V(S_t) on R_t exactly (docs/algorithm.md)."""
    p = make(1, 5, 700, 1)
    c, s = K.encode(p["S"], p["H"], p["B"])
    M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
    K.critic_update(c, s, M_re, M_im, np.array([123.5], F32), 1.0)
    assert abs(K.critic_value(c, s, M_re, M_im)[0] - 123.5) < 1e-3


def test_actor_grad_matches_reference_and_clips_both_sides():
    X, a, lo, adv, C, sigma = ppo_batch(400, 64, 3, seed=1)
    logp = np.empty(400, F32)
    gls = np.empty(3, F32)
    grad, loss = K.actor_grad(X, a, lo, adv, C, sigma, 0.2, logp_out=logp, grad_log_sigma_out=gls)
    g_ref, gls_ref, r = ref.policy_grad(X, a, lo, adv, C, sigma, 0.2)
    clipped_hi = ((adv > 0) & (r > 1.2)).sum()
    clipped_lo = ((adv < 0) & (r < 0.8)).sum()
    assert clipped_hi > 10 and clipped_lo > 10  # the test batch exercises both clips
    assert grad.shape == (64, 3) and grad.dtype == F32
    assert np.abs(grad - g_ref).max() <= 1e-4 * np.abs(g_ref).max()
    assert np.abs(gls - gls_ref).max() <= 1e-4 * np.abs(gls_ref).max()
    assert abs(loss - ref.policy_loss(X, a, lo, adv, C, sigma, 0.2)) <= 1e-5
    np.testing.assert_allclose(logp,
                               ref.log_prob(a.astype(np.float64), ref.actor_mean(X, C), sigma),
                               rtol=1e-5, atol=1e-4)


def central_difference(f, x, h):
    g = np.zeros_like(x, dtype=np.float64)
    for idx in np.ndindex(x.shape):
        xp, xm = x.astype(np.float64), x.astype(np.float64)
        xp[idx] += h
        xm[idx] -= h
        g[idx] = (f(xp) - f(xm)) / (2 * h)
    return g


def test_actor_grad_against_finite_differences():
    X, a, lo, adv, C, sigma = ppo_batch(60, 16, 2, seed=2)
    grad, _ = K.actor_grad(X, a, lo, adv, C, sigma, 0.2)
    fd = central_difference(lambda Cv: ref.policy_loss(X, a, lo, adv, Cv, sigma, 0.2), C, 1e-6)
    assert np.abs(grad - fd).max() <= 1e-4 * np.abs(fd).max()
    # The clip mask matters here: the gradient without it is far from the truth,
    # so a kernel that forgot it would fail the assertion above.
    mu = ref.actor_mean(X, C)
    r = np.exp(ref.log_prob(a.astype(np.float64), mu, sigma.astype(np.float64)) - lo)
    sigma64 = sigma.astype(np.float64)
    unmasked = -(X.astype(np.float64).T @ ((adv * r)[:, None] * (a - mu) / sigma64 ** 2)) / 60
    assert np.abs(unmasked - fd).max() > 0.05 * np.abs(fd).max()


def test_grad_log_sigma_against_finite_differences():
    X, a, lo, adv, C, sigma = ppo_batch(60, 16, 2, seed=3)
    gls = np.empty(2, F32)
    K.actor_grad(X, a, lo, adv, C, sigma, 0.2, grad_log_sigma_out=gls)
    fd = central_difference(
        lambda ls: ref.policy_loss(X, a, lo, adv, C, np.exp(ls), 0.2),
        np.log(sigma.astype(np.float64)), 1e-6)
    assert np.abs(gls - fd).max() <= 1e-4 * np.abs(fd).max()


def test_act_is_normalise_encode_mean_value():
    p = make(3, 17, 1500, 6)
    rng = p["rng"]
    obs = rng.standard_normal((3, 17)) * 20  # some normalised values clip at +-10
    mean = rng.standard_normal(17).astype(F32)
    inv_std = rng.uniform(0.2, 2.0, 17).astype(F32)
    outs = [np.empty(shape, F32) for shape in ((3, 17), (3, 1500), (3, 1500), (3, 6), (3,))]
    K.act(obs, mean, inv_std, 10.0, p["H"], p["B"], p["C"], p["M_re"], p["M_im"], *outs)
    s, c, sn, mu, v = outs
    s_ref, _, _, _, _ = ref.act(obs, mean, inv_std, 10.0, p["H"], p["B"], p["C"], p["M_re"],
                                p["M_im"])
    assert np.abs(s - s_ref).max() <= 1e-5 * 10 and np.abs(s).max() == 10
    # Downstream stages, from the kernel's own float32 s: exactly the batch kernels.
    c2, s2 = K.encode(s, p["H"], p["B"])
    np.testing.assert_array_equal(c, c2)
    np.testing.assert_array_equal(sn, s2)
    np.testing.assert_array_equal(mu, K.actor_mean(c, p["C"]))
    np.testing.assert_array_equal(v, K.critic_value(c, sn, p["M_re"], p["M_im"]))


# ---- the collection step: StepSampler ---------------------------------------------

def sampler_buffers(N, n, D, m, seed):
    rng = np.random.default_rng(seed)
    bufs = dict(raw_obs=np.zeros((N, n)), s=np.zeros((N, n), F32), cos=np.zeros((N, D), F32),
                sin=np.zeros((N, D), F32), mu=np.zeros((N, m), F32), values=np.zeros(N, F32),
                actions=np.zeros((N, m), F32),
                noise=(rng.standard_normal((N, m)) * 0.7).astype(F32))
    return bufs


@pytest.mark.parametrize("envs, stride, offset", [(1, 1, 0), (3, 3, 0), (1, 3, 2)])
def test_step_sampler_is_act_then_noise_and_clip_bit_for_bit(envs, stride, offset):
    """The fused step equals kernels.act followed by NumPy's add, maximum, minimum (the
    step loop before it), for one env, K envs, and a worker's column of rows."""
    n, D, m, T = 5, 40, 3, 6
    p = make(1, n, D, m, seed=envs + offset)
    mean = np.linspace(-1, 1, n).astype(F32)
    istd = np.linspace(0.5, 2, n).astype(F32)
    low, high = np.array([-1, -0.2, -2], F32), np.array([1, 0.2, 2], F32)
    N = T * stride
    bufs = sampler_buffers(N, n, D, m, seed=1)
    clipped = np.zeros((envs, m), F32)
    sample = K.StepSampler(mean, istd, 3.0, p["H"], p["B"], p["C"], p["M_re"], p["M_im"],
                           *bufs.values(), low, high, clipped, stride, offset)
    rng = np.random.default_rng(2)
    clips = 0
    for t in range(T):
        obs = rng.standard_normal((envs, n)) * 3
        sample(t, obs if envs > 1 else obs[0])
        r = slice(t * stride + offset, t * stride + offset + envs)
        want = [np.zeros((envs, n), F32), np.zeros((envs, D), F32), np.zeros((envs, D), F32),
                np.zeros((envs, m), F32), np.zeros(envs, F32)]
        K.act(obs, mean, istd, 3.0, p["H"], p["B"], p["C"], p["M_re"], p["M_im"], *want)
        for got, w in zip((bufs["s"], bufs["cos"], bufs["sin"], bufs["mu"], bufs["values"]), want):
            np.testing.assert_array_equal(got[r], w)
        np.testing.assert_array_equal(bufs["raw_obs"][r], obs)
        a = np.add(want[3], bufs["noise"][r])
        np.testing.assert_array_equal(bufs["actions"][r], a)
        np.testing.assert_array_equal(clipped, np.minimum(np.maximum(a, low), high))
        clips += int(np.sum((a < low) | (a > high)))
    assert clips > 0  # the clip was exercised
    # rows of other steps and columns are untouched
    touched = np.zeros(N, bool)
    for t in range(T):
        touched[t * stride + offset:t * stride + offset + envs] = True
    assert not bufs["raw_obs"][~touched].any() and not bufs["cos"][~touched].any()


def test_step_sampler_bad_input():
    n, D, m = 4, 16, 2
    p = make(1, n, D, m)
    mean, istd = np.zeros(n, F32), np.ones(n, F32)
    low, high = -np.ones(m, F32), np.ones(m, F32)
    bufs = sampler_buffers(6, n, D, m, seed=0)
    args = lambda **kw: dict(dict(obs_mean=mean, obs_inv_std=istd, obs_clip=5.0, H=p["H"],
                                  B=p["B"], C=p["C"], M_re=p["M_re"], M_im=p["M_im"], **bufs,
                                  low=low, high=high, clipped=np.zeros((1, m), F32)), **kw)
    sample = K.StepSampler(**args())
    with pytest.raises(ValueError, match="outside"):
        sample(6, np.zeros(n))
    with pytest.raises(K.KernelError) as e:
        sample(0, np.array([0.0, np.nan, 0.0, 0.0]))
    assert e.value.status == K.STATUS_NONFINITE
    with pytest.raises(ValueError, match="Fortran"):
        K.StepSampler(**args(C=np.ascontiguousarray(p["C"])))
    with pytest.raises(TypeError, match="float64"):
        K.StepSampler(**args(raw_obs=np.zeros((6, n), F32)))
    with pytest.raises(ValueError, match="shape"):
        K.StepSampler(**args(noise=np.zeros((5, m), F32)))
    with pytest.raises(ValueError, match="overlap"):
        K.StepSampler(**args(clipped=np.zeros((2, m), F32)), stride=1)
    with pytest.raises(ValueError, match="obs_clip"):
        K.StepSampler(**args(obs_clip=0.0))
    # an observation of another dtype or layout is converted, as np.copyto would
    sample(1, [1, 2, 3, 4])
    np.testing.assert_array_equal(bufs["raw_obs"][1], [1, 2, 3, 4])


# ---- properties over shapes -----------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(N=st.integers(1, 12), n=st.integers(1, 20), D=st.integers(1, 70), m=st.integers(1, 19),
       seed=st.integers(0, 2 ** 16))
def test_kernels_on_odd_shapes(N, n, D, m, seed):
    p = make(N, n, D, m, seed)
    c, s = K.encode(p["S"], p["H"], p["B"])
    P_ref = ref.project(p["S"], p["H"], p["B"])
    bound = project_bound(p["S"], p["H"], p["B"]) + 3e-7
    assert np.all(np.abs(c - np.cos(P_ref)) <= bound) and np.all(np.abs(s - np.sin(P_ref)) <= bound)
    mu = K.actor_mean(c, p["C"])
    assert np.all(np.abs(mu - ref.actor_mean(c, p["C"])) <= dot_bound(c, p["C"]))
    V = K.critic_value(c, s, p["M_re"], p["M_im"])
    vb = (dot_bound(c, p["M_re"][:, None]) + dot_bound(s, p["M_im"][:, None]))[:, 0] * 2 / D
    assert np.all(np.abs(V - ref.critic_value(c, s, p["M_re"], p["M_im"])) <= vb + 1e-7)
    X, a, lo, adv, C, sigma = ppo_batch(N, D, m, seed)
    grad, loss = K.actor_grad(X, a, lo, adv, C, sigma, 0.2)
    g_ref, _, _ = ref.policy_grad(X, a, lo, adv, C, sigma, 0.2)
    assert np.abs(grad - g_ref).max() <= 1e-4 * max(np.abs(g_ref).max(), 1e-6)
    assert abs(loss - ref.policy_loss(X, a, lo, adv, C, sigma, 0.2)) <= 1e-5 * max(1, abs(loss))


# ---- threads ----------------------------------------------------------------------

@pytest.mark.skipif(not K.has_openmp(), reason="built without OpenMP")
def test_results_do_not_depend_on_thread_count():
    p = make(700, 17, 1000, 6, seed=5)
    X, a, lo, adv, C, sigma = ppo_batch(700, 1000, 6, seed=5)
    targets = np.linspace(-5, 5, 700).astype(F32)

    def run():
        c, s = K.encode(p["S"], p["H"], p["B"])
        M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
        K.critic_update(c, s, M_re, M_im, targets, 0.05)
        g, loss = K.actor_grad(X, a, lo, adv, C, sigma, 0.2)
        return [K.project(p["S"], p["H"], p["B"]), c, s, K.actor_mean(c, p["C"]),
                K.critic_value(c, s, p["M_re"], p["M_im"]), M_re, M_im, g, np.array(loss)]

    before = K.get_num_threads()
    try:
        K.set_num_threads(1)
        one = run()
        K.set_num_threads(2)
        two = run()
    finally:
        K.set_num_threads(before)
    for x, y in zip(one, two):
        np.testing.assert_array_equal(x, y)


# ---- bad input: an exception, never a crash ------------------------------------------

def _args():
    p = make(4, 3, 8, 2)
    c, s = K.encode(p["S"], p["H"], p["B"])
    return p, c, s


def test_wrong_dtype_is_a_type_error():
    p, c, s = _args()
    with pytest.raises(TypeError, match="S must have dtype float32"):
        K.project(p["S"].astype(np.float64), p["H"], p["B"])
    with pytest.raises(TypeError, match="numpy.ndarray"):
        K.project(p["S"].tolist(), p["H"], p["B"])
    with pytest.raises(TypeError, match="C must have dtype"):
        K.actor_mean(c, p["C"].astype(np.float64))
    with pytest.raises(TypeError, match="obs must have dtype float64"):
        K.act(p["S"], np.zeros(3, F32), np.ones(3, F32), 10.0, p["H"], p["B"], p["C"],
              p["M_re"], p["M_im"],
              *[np.empty(x, F32) for x in ((4, 3), (4, 8), (4, 8), (4, 2), (4,))])
    with pytest.raises(TypeError):
        K.critic_update(c, s, p["M_re"].astype(np.float64), p["M_im"], np.zeros(4, F32), 0.1)


def test_wrong_shape_layout_or_value_is_a_value_error():
    p, c, s = _args()
    with pytest.raises(ValueError, match="H must have shape"):
        K.project(p["S"], p["H"][:2], p["B"])
    with pytest.raises(ValueError, match="B must have shape"):
        K.encode(p["S"], p["H"], p["B"][:-1])
    with pytest.raises(ValueError, match="must be 2-D"):
        K.project(p["S"][0], p["H"], p["B"])
    with pytest.raises(ValueError, match="C-contiguous"):
        K.project(np.asfortranarray(p["S"]), p["H"], p["B"])
    with pytest.raises(ValueError, match="C-contiguous"):
        K.critic_value(c[:, ::2], s[:, ::2], p["M_re"][:4], p["M_im"][:4])
    with pytest.raises(ValueError, match="empty"):
        K.project(p["S"][:0], p["H"], p["B"])
    with pytest.raises(ValueError, match="C must have shape"):
        K.actor_mean(c, p["C"][:5])
    with pytest.raises(ValueError, match="contiguous"):
        K.actor_mean(c, np.zeros((8, 4), F32)[:, ::2])
    with pytest.raises(ValueError, match="sin_P must have shape"):
        K.critic_value(c, s[:2], p["M_re"], p["M_im"])
    with pytest.raises(ValueError, match="targets must have shape"):
        K.critic_update(c, s, p["M_re"].copy(), p["M_im"].copy(), np.zeros(3, F32), 0.1)
    with pytest.raises(ValueError, match="beta"):
        K.critic_update(c, s, p["M_re"].copy(), p["M_im"].copy(), np.zeros(4, F32), float("nan"))
    with pytest.raises(ValueError, match="beta"):
        K.critic_update(c, s, p["M_re"].copy(), p["M_im"].copy(), np.zeros(4, F32), 0.0)
    M = np.zeros(8, F32)
    with pytest.raises(ValueError, match="overlap"):
        K.critic_update(c, s, M, M, np.zeros(4, F32), 0.1)
    a = np.zeros((4, 2), F32)
    z = np.zeros(4, F32)
    with pytest.raises(ValueError, match="sigma"):
        K.actor_grad(c, a, z, z, p["C"], np.array([0.5, 0.0], F32), 0.2)
    with pytest.raises(ValueError, match="sigma"):
        K.actor_grad(c, a, z, z, p["C"], np.array([0.5, np.nan], F32), 0.2)
    with pytest.raises(ValueError, match="clip_eps"):
        K.actor_grad(c, a, z, z, p["C"], p["sigma"], -0.1)
    with pytest.raises(ValueError, match="actions must have shape"):
        K.actor_grad(c, np.zeros((4, 1), F32), z, z, p["C"], p["sigma"], 0.2)
    with pytest.raises(ValueError, match="grad_out"):
        K.actor_grad(c, a, z, z, p["C"], p["sigma"], 0.2, grad_out=np.zeros((8, 2), F32))
    with pytest.raises(ValueError, match="threads"):
        K.set_num_threads(0)


def test_read_only_or_misshaped_outputs_are_refused():
    p, c, s = _args()
    ro = np.empty((4, 8), F32)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="writable"):
        K.project(p["S"], p["H"], p["B"], out=ro)
    with pytest.raises(ValueError, match="out must have shape"):
        K.project(p["S"], p["H"], p["B"], out=np.empty((4, 9), F32))
    M_ro = p["M_re"].copy()
    M_ro.flags.writeable = False
    with pytest.raises(ValueError, match="writable"):
        K.critic_update(c, s, M_ro, p["M_im"].copy(), np.zeros(4, F32), 0.1)


def test_act_rejects_non_finite_observations():
    p, _, _ = _args()
    outs = [np.empty(x, F32) for x in ((1, 3), (1, 8), (1, 8), (1, 2), (1,))]
    for bad in (np.nan, np.inf, -np.inf):
        obs = np.array([[0.0, bad, 1.0]])
        with pytest.raises(ValueError, match="NaN or inf"):
            K.act(obs, np.zeros(3, F32), np.ones(3, F32), 10.0, p["H"], p["B"], p["C"],
                  p["M_re"], p["M_im"], *outs)
    with pytest.raises(ValueError, match="v_out must have shape"):
        K.act(np.zeros((1, 3)), np.zeros(3, F32), np.ones(3, F32), 10.0, p["H"], p["B"], p["C"],
              p["M_re"], p["M_im"], *outs[:4], np.empty(2, F32))


# ---- row selection: shuffles and minibatches without copies ---------------------

def test_critic_update_rows_equals_the_gathered_batch():
    p = make(50, 4, 33, 1)
    c, s = K.encode(p["S"], p["H"], p["B"])
    targets = (p["rng"].standard_normal(50) * 20).astype(F32)
    rows = p["rng"].permutation(50)[:37]  # a partial permutation
    M1 = [p["M_re"].copy(), p["M_im"].copy()]
    M2 = [p["M_re"].copy(), p["M_im"].copy()]
    K.critic_update(c, s, *M1, targets, 0.05, rows=rows)
    K.critic_update(np.ascontiguousarray(c[rows]), np.ascontiguousarray(s[rows]), *M2,
                    np.ascontiguousarray(targets[rows]), 0.05)
    np.testing.assert_array_equal(M1[0], M2[0])
    np.testing.assert_array_equal(M1[1], M2[1])


def test_actor_grad_rows_equals_the_gathered_minibatch():
    X, a, lo, adv, C, sigma = ppo_batch(300, 64, 3, seed=4)
    rows = np.random.default_rng(0).permutation(300)[:120]
    lp1, lp2 = np.empty(120, F32), np.empty(120, F32)
    g1, l1 = K.actor_grad(X, a, lo, adv, C, sigma, 0.2, logp_out=lp1, rows=rows)
    g2, l2 = K.actor_grad(np.ascontiguousarray(X[rows]), np.ascontiguousarray(a[rows]),
                          np.ascontiguousarray(lo[rows]), np.ascontiguousarray(adv[rows]),
                          C, sigma, 0.2, logp_out=lp2)
    np.testing.assert_array_equal(g1, g2)
    np.testing.assert_array_equal(lp1, lp2)
    assert l1 == l2


def test_rows_out_of_range_or_wrong_type_are_refused():
    p, c, s = _args()
    M_re, M_im = p["M_re"].copy(), p["M_im"].copy()
    before = M_re.copy()
    for bad in (np.array([0, 4]), np.array([-1])):
        with pytest.raises(ValueError, match=r"rows must be in \[0, 4\)"):
            K.critic_update(c, s, M_re, M_im, np.zeros(4, F32), 0.1, rows=bad)
    np.testing.assert_array_equal(M_re, before)  # nothing written on error
    with pytest.raises(TypeError, match="rows must have dtype int64"):
        K.critic_update(c, s, M_re, M_im, np.zeros(4, F32), 0.1, rows=np.array([0, 1], np.int32))
    a = np.zeros((4, 2), F32)
    z = np.zeros(4, F32)
    with pytest.raises(ValueError, match=r"rows must be in \[0, 4\)"):
        K.actor_grad(c, a, z, z, p["C"], p["sigma"], 0.2, rows=np.array([3, 9]))
    with pytest.raises(ValueError, match="logp_out must have shape"):
        K.actor_grad(c, a, z, z, p["C"], p["sigma"], 0.2, rows=np.array([1, 2]),
                     logp_out=np.empty(4, F32))


def test_kernel_statuses_are_kernel_errors():
    """A non-OK C status is a KernelError (a ValueError) carrying the code; the int16
    wrapper raises the same class."""
    p, c, s = _args()
    outs = [np.empty(x, F32) for x in ((1, 3), (1, 8), (1, 8), (1, 2), (1,))]
    with pytest.raises(K.KernelError) as e:
        K.act(np.array([[0.0, np.nan, 1.0]]), np.zeros(3, F32), np.ones(3, F32), 10.0, p["H"],
              p["B"], p["C"], p["M_re"], p["M_im"], *outs)
    assert e.value.status == K.STATUS_NONFINITE and e.value.status_name == "HDPG_ERR_NONFINITE"
    assert isinstance(e.value, ValueError)
    with pytest.raises(K.KernelError) as e:
        K.critic_update(c, s, p["M_re"].copy(), p["M_im"].copy(), np.zeros(4, F32), 0.1,
                        rows=np.array([0, 4]))
    assert e.value.status == K.STATUS_VALUE
    codes = [K.STATUS_OK, K.STATUS_NULL, K.STATUS_SIZE, K.STATUS_VALUE, K.STATUS_FORMAT,
             K.STATUS_CHECKSUM, K.STATUS_NONFINITE]
    assert codes == list(range(7))
    import pickle
    back = pickle.loads(pickle.dumps(e.value))
    assert type(back) is K.KernelError and back.status == K.STATUS_VALUE
    assert str(back) == str(e.value)
    q15 = pytest.importorskip("hdpg._q15")
    with pytest.raises(K.KernelError):
        q15.quantize_obs(np.full((1, 2), np.inf), np.zeros(2), np.ones(2), 10.0, 11)


def test_one_kernel_thread_by_default_unless_omp_num_threads_says():
    """A fresh process runs the kernels on one thread (two were slower on a busy
    machine); OMP_NUM_THREADS still chooses."""
    import os
    import subprocess
    import sys
    code = "from hdpg import kernels; print(kernels.get_num_threads())"
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, cwd=os.path.dirname(__file__))
    assert out.stdout.strip() == "1"
    if K.has_openmp():
        out = subprocess.run([sys.executable, "-c", code], env=dict(env, OMP_NUM_THREADS="2"),
                             capture_output=True, text=True, check=True,
                             cwd=os.path.dirname(__file__))
        assert out.stdout.strip() == "2"
