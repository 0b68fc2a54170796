"""int16 training: the fixed-point critic update (C == golden model, bit for bit),
its behaviour (it regresses V like the float update), and the int16 act used while
collecting (== the int16 policy of the same master copies)."""
import numpy as np
import pytest

from hdpg.q15 import formats, golden as q
from hdpg.q15.formats import W_FRAC
from hdpg.q15.quantize import frac_bits_for, quantize_targets, step_q, weights_to_q15

q15 = pytest.importorskip("hdpg._q15")
kernels = pytest.importorskip("hdpg.kernels")


def encodings(rng, N, D):
    theta = rng.integers(0, 1 << 32, (N, D), dtype=np.uint64).astype(np.uint32)
    return q.sincos(theta)


@pytest.mark.parametrize("N,D", [(1, 1), (7, 3), (40, 65), (25, 300)])
def test_critic_update_bit_exact(N, D):
    rng = np.random.default_rng(N * 1000 + D)
    c, s = encodings(rng, N, D)
    R = quantize_targets(rng.standard_normal(N) * 50)
    Wr = rng.integers(-2 ** 24, 2 ** 24, D).astype(np.int32)
    Wi = rng.integers(-2 ** 24, 2 ** 24, D).astype(np.int32)
    st = step_q(0.05, D)
    for rows in (None, rng.permutation(N), rng.integers(0, N, 2 * N)):
        gr, gi = q.critic_update(c, s, Wr, Wi, R, st, rows=rows)
        cr, ci = Wr.copy(), Wi.copy()
        q15.critic_update(c, s, cr, ci, R, st, W_FRAC, rows=rows)
        np.testing.assert_array_equal(cr, gr)
        np.testing.assert_array_equal(ci, gi)


def test_critic_update_saturates_like_golden():
    rng = np.random.default_rng(3)
    N, D = 6, 16
    c, s = encodings(rng, N, D)
    R = np.array([formats.INT32_MAX, formats.INT32_MIN] * 3, np.int32)       # huge targets
    Wr = np.full(D, formats.INT32_MAX - 5, np.int32)
    Wi = np.full(D, formats.INT32_MIN + 5, np.int32)
    st = step_q(1.0, D)
    gr, gi = q.critic_update(c, s, Wr, Wi, R, st)
    q15.critic_update(c, s, Wr, Wi, R, st, W_FRAC)
    np.testing.assert_array_equal(Wr, gr)
    np.testing.assert_array_equal(Wi, gi)


@pytest.mark.parametrize("w_frac", [W_FRAC, 15, 28, 30, 5])
def test_critic_update_on_the_whole_int_ranges_is_golden(w_frac):
    """Every int16 input (-32768 included), int32 masters near both limits, steps up to
    beta / D = 1 and targets at the int32 limits: the 32-bit lanes of the W update
    (45 - w_frac in [17, 30]) and the int64 fallback (other w_frac) equal the golden
    model."""
    rng = np.random.default_rng(w_frac)
    N, D = 64, 33
    c = rng.integers(-32768, 32768, (N, D)).astype(np.int16)
    s = rng.integers(-32768, 32768, (N, D)).astype(np.int16)
    c[0, :3], s[0, :3] = (-32768, 32767, 0), (32767, -32768, -1)
    R = rng.integers(formats.INT32_MIN, formats.INT32_MAX, N, endpoint=True).astype(np.int32)
    R[:4] = (formats.INT32_MIN, formats.INT32_MAX, 0, -1)
    for st in (1, 1 << 20, step_q(0.05, D), formats.INT32_MAX):
        Wr = rng.integers(formats.INT32_MIN, formats.INT32_MAX, D, endpoint=True).astype(np.int32)
        Wi = rng.integers(-2 ** 20, 2 ** 20, D).astype(np.int32)
        Wr[:2] = (formats.INT32_MAX, formats.INT32_MIN)
        rows = rng.permutation(N)
        gr, gi = q.critic_update(c, s, Wr, Wi, R, st, rows=rows, w_frac=w_frac)
        q15.critic_update(c, s, Wr, Wi, R, st, w_frac, rows=rows)
        np.testing.assert_array_equal(Wr, gr)
        np.testing.assert_array_equal(Wi, gi)


@pytest.mark.parametrize("D", [29, 1000, 1500])
@pytest.mark.parametrize("w_frac", [W_FRAC, 12, 13, 15, 16, 28, 29, 30, 5])
def test_critic_update_simd_at_the_bounds_is_golden(D, w_frac):
    """The AVX2 update (45 - w_frac in [16, 32]; the portable 32-bit lanes cover [17, 30],
    the int64 fallback the rest) and the portable twin equal the golden model on rows at
    the bounds: masters at INT32_MIN / INT32_MAX and just inside them (saturation both
    ways), rows of -32768 and of 32767 only, D not a multiple of the vector width, targets
    at the int32 limits and near V, steps up to INT32_MAX, and rows repeated; also with
    masters small enough that nothing saturates (the path that skips the check)."""
    rng = np.random.default_rng(D * 100 + w_frac)
    N = 6
    c = rng.integers(-32768, 32768, (N, D)).astype(np.int16)
    s = rng.integers(-32768, 32768, (N, D)).astype(np.int16)
    c[0], s[0] = -32768, -32768
    c[1], s[1] = 32767, -32768
    c[2, ::3], s[2, 1::3] = -32768, 32767
    R = rng.integers(-2 ** 27, 2 ** 27, N).astype(np.int32)
    R[:2] = (formats.INT32_MIN, formats.INT32_MAX)
    rows = np.array([0, 0, 3, 1, 5, 5, 2, 4, 1, 0, 2, 2, 3], np.int64)
    lo, hi = formats.INT32_MIN, formats.INT32_MAX
    for st in (1, 1 << 20, step_q(0.05, D), formats.INT32_MAX):
        for big in (True, False):
            if big:
                Wr = rng.integers(lo, hi, D, endpoint=True).astype(np.int32)
                Wi = rng.integers(-2 ** 20, 2 ** 20, D).astype(np.int32)
                Wr[::4], Wr[1::4] = hi - rng.integers(0, 1 << 16), lo + rng.integers(0, 1 << 16)
                Wi[2::5], Wi[3::5] = hi, lo
            else:
                Wr = rng.integers(-2 ** 10, 2 ** 10, D).astype(np.int32)
                Wi = rng.integers(-2 ** 10, 2 ** 10, D).astype(np.int32)
            gr, gi = q.critic_update(c, s, Wr, Wi, R, st, rows=rows, w_frac=w_frac)
            for portable in (False, True):
                cr, ci = Wr.copy(), Wi.copy()
                q15.critic_update(c, s, cr, ci, R, st, w_frac, rows=rows, portable=portable)
                np.testing.assert_array_equal(cr, gr)
                np.testing.assert_array_equal(ci, gi)


def test_critic_update_moves_value_by_beta_delta():
    """|e^{iP}|^2 = 1 per component, so one update moves V(S_t) by beta * delta
    (docs/algorithm.md); in fixed point up to the rounding of the steps and of cos^2 + sin^2."""
    rng = np.random.default_rng(1)
    D = 1000
    c, s = encodings(rng, 1, D)
    Wr = np.zeros(D, np.int32)
    Wi = np.zeros(D, np.int32)
    R = quantize_targets([100.0])
    q15.critic_update(c, s, Wr, Wi, R, step_q(0.05, D), W_FRAC)
    V = q.critic_value(c, s, *weights_to_q15(Wr, Wi)) / 2.0 ** 16
    assert V[0] == pytest.approx(5.0, rel=2e-3)


def test_critic_update_rejects_bad_arguments():
    c = np.zeros((2, 4), np.int16)
    W = np.zeros(4, np.int32)
    R = np.zeros(2, np.int32)
    with pytest.raises(ValueError):
        q15.critic_update(c, c, W, W.copy(), R, 10, W_FRAC, rows=np.array([0, 2]))
    with pytest.raises(ValueError):
        q15.critic_update(c, c, W, W.copy(), R, 10, 0)
    with pytest.raises(TypeError):
        q15.critic_update(c, c, W.astype(np.int64), W, R, 10, W_FRAC)
    with pytest.raises(ValueError):
        q15.critic_update(c, c, W, W.copy(), R[:1], 10, W_FRAC)
    # the C statuses, as the float kernel's: rows out of range, a bad exponent
    with pytest.raises(kernels.KernelError, match=r"rows must be in \[0, 2\)") as e:
        q15.critic_update(c, c, W, W.copy(), R, 10, W_FRAC, rows=np.array([0, 2]))
    assert e.value.status == kernels.STATUS_VALUE
    with pytest.raises(kernels.KernelError) as e:
        q15.critic_update(c, c, W, W.copy(), R, 10, 0)
    assert e.value.status == kernels.STATUS_VALUE and "rows" not in str(e.value)
    with pytest.raises(ValueError, match="overlap"):
        q15.critic_update(c, c, W, W, R, 10, W_FRAC)
    with pytest.raises(TypeError, match="rows must have dtype int64"):
        q15.critic_update(c, c, W, W.copy(), R, 10, W_FRAC, rows=np.array([0, 1], np.int32))


def test_weights_to_q15_matches_from_float():
    rng = np.random.default_rng(2)
    Wr = rng.integers(-2 ** 26, 2 ** 26, 50).astype(np.int32)
    Wi = rng.integers(-2 ** 20, 2 ** 20, 50).astype(np.int32)
    mr, mi, f = weights_to_q15(Wr, Wi)
    M = max(np.abs(Wr).max(), np.abs(Wi).max()) * 2.0 ** -W_FRAC
    assert f == frac_bits_for(M, formats.WEIGHT_FRAC_MIN, formats.WEIGHT_FRAC_MAX)
    np.testing.assert_array_equal(mr, q.rshift_round(Wr.astype(np.int64), W_FRAC - f))
    assert np.abs(mr).max() <= 32767 and np.abs(mr).max() > 16383


def test_int16_training_end_to_end():
    """precision='int16': the agent collects with the int16 act (== the golden model of
    the synced int16 policy), updates the int32 critic, and is deterministic."""
    pytest.importorskip("gymnasium")
    from hdpg.agent import HDPG

    def run():
        m = HDPG("InvertedPendulum-v4", seed=3, precision="int16", update_every=500, dim=64)
        m.learn(1000)
        return m
    m = run()
    assert np.abs(m.critic.W_re).max() > 0 and m.num_updates == 2
    forward = m.bound().forward
    policy = m.backend.policy
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((5, m.n))
    K, n, D, mm = 5, m.n, m.dim, m.m
    s, c, si = (np.zeros((K, n), np.float32), np.zeros((K, D), np.float32),
                np.zeros((K, D), np.float32))
    mu, v = np.zeros((K, mm), np.float32), np.zeros(K, np.float32)
    forward(obs, s, c, si, mu, v)
    gmu, gV = q.golden_act(obs, **policy.fields())
    np.testing.assert_array_equal(mu, (gmu * 2.0 ** -16).astype(np.float32))
    np.testing.assert_array_equal(v, (gV * 2.0 ** -16).astype(np.float32))
    S_q = q.quantize_obs(obs, policy.obs_mean, policy.obs_inv_std, policy.obs_clip,
                         policy.s_frac)
    gc, gs = q.encode(S_q, policy.H_q, policy.B_q, policy.phase_shift)
    np.testing.assert_array_equal(c * 32768.0, gc)
    np.testing.assert_array_equal(si * 32768.0, gs)
    m2 = run()
    np.testing.assert_array_equal(m2.critic.W_re, m.critic.W_re)
    np.testing.assert_array_equal(m2.actor.C, m.actor.C)


def test_the_int16_backend_quantises_again_when_what_it_was_bound_to_changes():
    """No caller tells the int16 backend that the model changed: bind() compares what it
    was quantised from (C, the normaliser, the critic's master copy) and re-quantises
    when any of it differs, so predict after an update, a load or set_parameters sees
    the new model."""
    from hdpg.agent import HDPG
    m = HDPG("InvertedPendulum-v4", seed=3, precision="int16", update_every=500, dim=64)
    m.learn(500)
    obs = np.random.default_rng(1).standard_normal((4, m.n))
    first = m.bound()
    assert m.bound() is first  # nothing changed: the same quantised model
    before = m.action_mean(obs)
    m.actor.C *= 2.0
    assert m.bound() is not first
    after = m.action_mean(obs)
    assert not np.array_equal(before, after)
    m.actor.C /= 2.0  # back: quantised again, to the same integers as at first
    np.testing.assert_array_equal(m.action_mean(obs), before)
    m.critic.W_re[:] += 1000
    assert m.bound() is not first
    m.close()


@pytest.mark.parametrize("K, stride, offset", [(1, 1, 0), (3, 3, 0), (1, 2, 1)])
def test_the_int16_step_sampler_is_the_forward_pass_plus_noise_and_clip(K, stride, offset):
    """Q15StepSampler (one C call per step) writes the buffer rows the int16 forward pass
    and NumPy write (the step as hdpg/forward.py's ViewSampler took it before), bit for
    bit: raw and normalised observation, cos, sin, μ, V, the noisy action and its clip
    (NaN propagates through the clip as np.maximum/np.minimum)."""
    from types import SimpleNamespace
    from hdpg.agent import HDPG
    m = HDPG("InvertedPendulum-v4", seed=3, precision="int16", update_every=500, dim=64)
    m.learn(500)
    bound = m.bound()
    n, D, mm, T = m.n, m.dim, m.m, 6
    N = T * stride
    rng = np.random.default_rng(K)
    bufs = []
    for _ in range(2):
        b = SimpleNamespace(raw_obs=np.zeros((N, n)), s=np.zeros((N, n), np.float32),
                            cos=np.zeros((N, D), np.float32), sin=np.zeros((N, D), np.float32),
                            mu=np.zeros((N, mm), np.float32), values=np.zeros(N, np.float32),
                            actions=np.zeros((N, mm), np.float32),
                            noise=(rng.standard_normal((N, mm)) * 3).astype(np.float32))
        bufs.append(b)
    bufs[1].noise[:] = bufs[0].noise
    bufs[0].noise[0, 0] = np.nan
    bufs[1].noise[0, 0] = np.nan
    low, high = np.full(mm, -1.0, np.float32), np.full(mm, 0.5, np.float32)
    clipped = np.zeros((K, mm), np.float32)
    sample = bound.sampler(bufs[0], low, high, clipped, stride, offset)
    for t in range(T):
        obs = rng.standard_normal((K, n))
        sample(t, obs)
        rows = slice(t * stride + offset, t * stride + offset + K)
        b = bufs[1]
        np.copyto(b.raw_obs[rows], obs)
        bound.forward(b.raw_obs[rows], b.s[rows], b.cos[rows], b.sin[rows], b.mu[rows],
                      b.values[rows])
        np.add(b.mu[rows], b.noise[rows], out=b.actions[rows])
        np.testing.assert_array_equal(clipped, np.minimum(np.maximum(b.actions[rows], low), high))
    for name in ("raw_obs", "s", "cos", "sin", "mu", "values", "actions"):
        np.testing.assert_array_equal(getattr(bufs[0], name), getattr(bufs[1], name), name)
    m.close()
