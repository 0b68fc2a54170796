"""The C int16 kernels (hdpg._q15) match the golden model (hdpg.q15.golden) bit for bit,
in both paths (the fastest of this CPU and the portable C), on random inputs, on odd
sizes and on the edges; the committed C table is the generator's; the wrapper rejects
bad arguments and turns C statuses into KernelError."""
import os
import re

import numpy as np
import pytest

from hdpg.q15 import formats, golden as q
from hdpg.q15.policy import QuantizedPolicy
from hdpg.q15.synthetic import random_model

q15 = pytest.importorskip("hdpg._q15")
kernels = pytest.importorskip("hdpg.kernels")

CSRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "csrc")
PATHS = pytest.mark.parametrize("portable", [False, True], ids=["fast", "portable"])

ODD_D = (1, 3, 7, 17, 63, 64, 65, 129, 1500)


def rand_i16(rng, shape, full=True):
    lo = -32768 if full else -32767
    return rng.integers(lo, 32768, shape).astype(np.int16)


def policy(n=17, D=65, m=6, seed=0):
    mdl = random_model(n=n, D=D, m=m, seed=seed)
    return mdl, QuantizedPolicy.from_float(
        mdl["H"], mdl["B"], mdl["C"], mdl["M_re"], mdl["M_im"], mdl["obs_mean"],
        mdl["obs_inv_std"], 10.0, backend="numpy")


def model(p, critic=True):
    """The C act path of a QuantizedPolicy's arrays (without the critic: critic=False)."""
    f = p.fields()
    if not critic:
        f.update(M_re_q=None, M_im_q=None, m_frac=None)
    return q15.Q15Model(**f)


def test_table_matches_golden():
    np.testing.assert_array_equal(q15.cos_table(), formats.cos_table())


def test_packed_sincos_table_holds_the_cos_and_sin_pairs():
    """Entry i: (T[k], T[k+1] - T[k]) as two int16 in each 32-bit half, k = i (cos, low
    half) and k = i - 128 mod 512 (sin, high half)."""
    t = formats.cos_table().astype(np.int64)
    e = formats.packed_sincos_table()
    assert e.dtype == np.uint64 and e.shape == (512,)
    u = np.stack([(e >> np.uint64(16 * w)) & np.uint64(0xFFFF) for w in range(4)],
                 1).astype(np.int64)
    words = u - (u >= 32768) * 65536                                  # int16, two's complement
    i = np.arange(512)
    for half, k in ((0, i), (1, (i - 128) % 512)):
        np.testing.assert_array_equal(words[:, 2 * half], t[k])
        np.testing.assert_array_equal(words[:, 2 * half + 1], t[k + 1] - t[k])
    np.testing.assert_array_equal(e & 0xFFFFFFFF,
                                  formats.packed_table().astype(np.int64) & 0xFFFFFFFF)


@pytest.mark.skipif(not os.path.isfile(os.path.join(CSRC, "q15_table.c")),
                    reason="needs the source tree's csrc/")
def test_committed_table_file_is_the_generators_output():
    with open(os.path.join(CSRC, "q15_table.c")) as f:
        assert f.read() == formats.c_table_source()


@pytest.mark.skipif(not os.path.isfile(os.path.join(CSRC, "hdpg_q15.h")),
                    reason="needs the source tree's csrc/")
def test_format_constants_mirror_the_header():
    with open(os.path.join(CSRC, "hdpg_q15.h")) as f:
        defs = dict(re.findall(r"#define HDPG_Q15_(\w+) (-?\d+)\b", f.read()))
    assert int(defs["LUT_BITS"]) == formats.LUT_BITS
    assert int(defs["LUT_FRAC"]) == formats.LUT_FRAC_BITS
    assert int(defs["COS_MAX"]) == formats.COS_MAX
    assert int(defs["OUT_FRAC"]) == formats.OUT_FRAC
    assert (int(defs["WFRAC_MIN"]), int(defs["WFRAC_MAX"])) == (formats.WEIGHT_FRAC_MIN,
                                                                 formats.WEIGHT_FRAC_MAX)
    assert int(defs["SIMD_NONE"]) == q15.SIMD_NONE and int(defs["SIMD_AVX2"]) == q15.SIMD_AVX2
    from hdpg.q15.generator import MULT_MAX
    assert int(defs["GEN_MULT_MAX"]) == MULT_MAX
    assert q15.simd_level() in (q15.SIMD_NONE, q15.SIMD_AVX2)


@PATHS
@pytest.mark.parametrize("D", ODD_D)
def test_project_encode_bit_exact(D, portable):
    rng = np.random.default_rng(D)
    for N, n in ((1, 1), (3, 17), (2, 4), (2, 2), (1, 3), (2, 5)):   # n <= 4: column by column
        S = rand_i16(rng, (N, n))                 # full int16 range, -32768 included
        H = rand_i16(rng, (n, D))
        B = rng.integers(0, 1 << 16, D).astype(np.uint16)
        for sh in (0, 5, 31):
            th = q15.project(S, H, B, sh, portable=portable)
            np.testing.assert_array_equal(th, q.project(S, H, B, sh))
            c, s = q15.encode(S, H, B, sh, portable=portable)
            gc, gs = q.encode(S, H, B, sh)
            np.testing.assert_array_equal(c, gc)
            np.testing.assert_array_equal(s, gs)


@PATHS
def test_sincos_bit_exact_everywhere(portable):
    rng = np.random.default_rng(0)
    th = np.concatenate([rng.integers(0, 1 << 32, 200_000, dtype=np.uint64),
                         np.arange(0, 1 << 32, 1 << 15, dtype=np.uint64),   # all table cells
                         np.arange(-64, 64, dtype=np.int64).astype(np.uint64) % (1 << 32),
                         (np.arange(-64, 64) + (1 << 30)).astype(np.uint64)]).astype(np.uint32)
    c, s = q15.sincos(th, portable=portable)
    gc, gs = q.sincos(th)
    np.testing.assert_array_equal(c, gc)
    np.testing.assert_array_equal(s, gs)
    c2, s2 = q15.sincos(th.reshape(-1, 8), portable=portable)       # any shape
    np.testing.assert_array_equal(c2.ravel(), gc)


@PATHS
@pytest.mark.parametrize("D", ODD_D)
def test_actor_critic_bit_exact(D, portable):
    rng = np.random.default_rng(100 + D)
    for N, m in ((1, 1), (4, 6), (3, 3)):
        X = rand_i16(rng, (N, D))
        Y = rand_i16(rng, (N, D))
        Ct = rand_i16(rng, (m, D))
        cf = rng.integers(1, 41, m).astype(np.int8)
        np.testing.assert_array_equal(q15.actor_mean(X, Ct, cf, portable=portable),
                                      q.actor_mean(X, Ct, cf))
        Mr, Mi = rand_i16(rng, D), rand_i16(rng, D)
        for mf in (1, 2, 17, 40):
            np.testing.assert_array_equal(q15.critic_value(X, Y, Mr, Mi, mf, portable=portable),
                                          q.critic_value(X, Y, Mr, Mi, mf))


@PATHS
def test_accumulator_saturation_bit_exact(portable):
    D = 1500
    X = np.full((2, D), -32768, np.int16)
    X[1] = 32767
    Ct = np.full((2, D), -32768, np.int16)
    cf = np.array([1, 40], np.int8)
    mu = q15.actor_mean(X, Ct, cf, portable=portable)
    np.testing.assert_array_equal(mu, q.actor_mean(X, Ct, cf))
    assert mu[0, 0] == formats.INT32_MAX and mu[1, 0] == formats.INT32_MIN  # saturated both ways
    V = q15.critic_value(X, X, Ct[0], Ct[0], 1, portable=portable)
    np.testing.assert_array_equal(V, q.critic_value(X, X, Ct[0], Ct[0], 1))
    assert V[0] == formats.INT32_MAX


def test_quantize_obs_bit_exact_and_edges():
    rng = np.random.default_rng(5)
    mean = rng.standard_normal(17)
    inv = rng.uniform(0.1, 10, 17)
    obs = np.concatenate([rng.standard_normal((500, 17)) * 5,
                          rng.standard_normal((50, 17)) * 1e6,               # clipped
                          mean + np.array([0.5, 1.5, -0.5, -2.5])[:, None] / 2048 / inv,
                          np.full((1, 17), 1e308), np.full((1, 17), -1e308)])
    for clip, sf in ((10.0, 11), (5.0, 12), (1e4, 15), (0.5, 0)):
        np.testing.assert_array_equal(q15.quantize_obs(obs, mean, inv, clip, sf),
                                      q.quantize_obs(obs, mean, inv, clip, sf))
    s = q15.quantize_obs(obs, mean, inv, 10.0, 11)
    assert np.abs(s).max() == 20480                  # the largest |s| the clip lets through
    for bad in (np.nan, np.inf):
        o = obs[:2].copy()
        o[1, 3] = bad
        with pytest.raises(ValueError):
            q15.quantize_obs(o, mean, inv, 10.0, 11)
        with pytest.raises(kernels.KernelError) as e:
            q15.quantize_obs(o, mean, inv, 10.0, 11)
        assert e.value.status == kernels.STATUS_NONFINITE


@pytest.mark.parametrize("D,n,m", [(1, 1, 1), (7, 3, 2), (64, 17, 6), (65, 17, 6),
                                   (1500, 17, 6), (301, 11, 1), (16, 2, 1), (256, 16, 3),
                                   (257, 16, 3), (527, 17, 7)])
@PATHS
def test_act_bit_exact(D, n, m, portable):
    mdl, p = policy(n=n, D=D, m=m, seed=D)
    rng = np.random.default_rng(D)
    obs = np.concatenate([mdl["obs_mean"] + rng.standard_normal((20, n)) * 3,
                          mdl["obs_mean"] + 1e3 * np.sign(rng.standard_normal((2, n)))])
    mu, V = model(p).act(obs, portable=portable)
    gmu, gV = q.golden_act(obs, **p.fields())
    np.testing.assert_array_equal(mu, gmu)
    np.testing.assert_array_equal(V, gV)
    # one observation at a time, and without the critic
    lean = model(p, critic=False)
    for i in (0, len(obs) - 1):
        mu1, _ = lean.act(obs[i:i + 1], portable=portable)
        np.testing.assert_array_equal(mu1[0], gmu[i])


def test_policy_backends_agree():
    mdl, p = policy(D=129)
    pc = QuantizedPolicy.from_float(mdl["H"], mdl["B"], mdl["C"], mdl["M_re"], mdl["M_im"],
                                    mdl["obs_mean"], mdl["obs_inv_std"], 10.0, backend="c")
    obs = np.random.default_rng(1).standard_normal((9, 17)) * 4
    np.testing.assert_array_equal(pc.predict(obs), p.predict(obs))
    np.testing.assert_array_equal(pc.value(obs), p.value(obs))
    np.testing.assert_array_equal(pc.predict(obs[0]), p.predict(obs[0]))


def test_act_into_given_outputs_and_errors():
    mdl, p = policy(D=33, m=2)
    model = q15.Q15Model(**p.fields())
    obs = np.zeros((2, 17))
    mu = np.empty((2, 2), np.int32)
    V = np.empty(2, np.int32)
    s = np.empty((2, 17), np.int16)
    r = model.act(obs, mu, V, s)
    assert r[0] is mu and r[1] is V
    np.testing.assert_array_equal(s, q.quantize_obs(obs, p.obs_mean, p.obs_inv_std, 10.0, 11))
    with pytest.raises(TypeError):
        model.act(obs, mu.astype(np.int64), V, s)
    with pytest.raises(ValueError):
        model.act(obs, mu[:1], V, s)
    with pytest.raises(ValueError):
        model.act(np.zeros((2, 5)))
    with pytest.raises(ValueError):
        model.act(np.full((1, 17), np.nan))
    with pytest.raises(TypeError):
        model.act(np.zeros((1, 17), np.int64))
    with pytest.raises(TypeError):
        model.act([[0.0] * 17])


def test_wrapper_rejects_bad_arguments():
    S = np.zeros((2, 3), np.int16)
    H = np.zeros((3, 5), np.int16)
    B = np.zeros(5, np.uint16)
    with pytest.raises(TypeError):
        q15.project(S.astype(np.int32), H, B, 4)
    with pytest.raises(TypeError):
        q15.project(S, H.astype(np.float32), B, 4)
    with pytest.raises(TypeError):
        q15.project(S, H, B.astype(np.int16), 4)
    with pytest.raises(ValueError):
        q15.project(S, H[:2], B, 4)
    with pytest.raises(ValueError):
        q15.project(S, H, B[:4], 4)
    for sh in (-1, 32):
        with pytest.raises(ValueError):
            q15.encode(S, H, B, sh)
    with pytest.raises(ValueError):
        q15.project(np.zeros((0, 3), np.int16), H, B, 4)
    with pytest.raises(TypeError):
        q15.sincos(np.zeros(4, np.int32))
    with pytest.raises(TypeError):
        q15.sincos([1, 2])
    X = np.zeros((2, 5), np.int16)
    with pytest.raises(ValueError):
        q15.actor_mean(X, np.zeros((3, 4), np.int16), np.ones(3, np.int8))
    with pytest.raises(ValueError):
        q15.actor_mean(X, np.zeros((3, 5), np.int16), np.ones(2, np.int8))
    with pytest.raises(ValueError):          # exponent out of [1, 40]: the C status
        q15.actor_mean(X, np.zeros((3, 5), np.int16), np.zeros(3, np.int8))
    with pytest.raises(ValueError):
        q15.critic_value(X, X, B.astype(np.int16), B.astype(np.int16), 0)
    with pytest.raises(ValueError):
        q15.critic_value(X, X[:1], B.astype(np.int16), B.astype(np.int16), 3)
    with pytest.raises(ValueError):
        q15.quantize_obs(np.zeros((1, 3)), np.zeros(3), np.ones(3), 10.0, 16)
    with pytest.raises(ValueError):
        q15.quantize_obs(np.zeros((1, 3)), np.zeros(2), np.ones(3), 10.0, 11)
    with pytest.raises(ValueError):
        q15.quantize_obs(np.zeros((1, 3)), np.zeros(3), np.ones(3), np.inf, 11)


def test_non_contiguous_inputs_are_refused_not_copied():
    """As hdpg._kernels: a strided view is a ValueError (no silent copy); its contiguous
    copy gives the golden bits."""
    rng = np.random.default_rng(2)
    S = rand_i16(rng, (4, 6))[:, ::2]
    H = rand_i16(rng, (6, 10))[::2]
    B = rng.integers(0, 1 << 16, 20).astype(np.uint16)[::2]
    c = np.ascontiguousarray
    for args in ((S, c(H), c(B)), (c(S), H, c(B)), (c(S), c(H), B)):
        with pytest.raises(ValueError, match="C-contiguous"):
            q15.project(*args, 3)
    np.testing.assert_array_equal(q15.project(c(S), c(H), c(B), 3), q.project(S, H, B, 3))
    with pytest.raises(ValueError, match="C-contiguous"):
        q15.sincos(np.zeros((4, 4), np.uint32)[:, ::2])
    X = rand_i16(rng, (3, 8))
    with pytest.raises(ValueError, match="C-contiguous"):
        q15.actor_mean(X, rand_i16(rng, (2, 16))[:, ::2], np.ones(2, np.int8))
    with pytest.raises(TypeError, match="obs must have dtype float64"):
        q15.quantize_obs(np.zeros((1, 3), np.float32), np.zeros(3), np.ones(3), 10.0, 11)


@pytest.mark.parametrize("D,n,m", [(16, 2, 1), (1500, 17, 6), (531, 9, 3)])
def test_act_extreme_weights_bit_exact(D, n, m):
    """Every weight at -32768 or +32767 and |s_q| = 32767: the largest pair sums of the
    SIMD paths (pmaddwd) in the phase, actor and critic, against the golden model."""
    rng = np.random.default_rng(D)
    ext = lambda shape: np.where(rng.random(shape) < 0.6, -32768, 32767).astype(np.int16)
    p = QuantizedPolicy(H_q=ext((n, D)), B_q=rng.integers(0, 1 << 16, D).astype(np.uint16),
                        Ct_q=ext((m, D)), M_re_q=ext(D), M_im_q=ext(D),
                        c_frac=np.arange(1, m + 1, dtype=np.int8), s_frac=11, h_frac=21,
                        m_frac=40, obs_mean=np.zeros(n), obs_inv_std=np.ones(n),
                        obs_clip=16.0, backend="c")
    obs = np.where(rng.random((5, n)) < 0.5, -1e9, 1e9)
    gmu, gV = q.golden_act(obs, **p.fields())
    for portable in (False, True):
        mu, V = model(p).act(obs, portable=portable)
        np.testing.assert_array_equal(mu, gmu)
        np.testing.assert_array_equal(V, gV)


# ---- every kernel, both paths, odd sizes (ggml's _ref pairing) -----------------------

ODD = (1, 3, 7, 17, 33)


@PATHS
@pytest.mark.parametrize("D", ODD + (65, 129, 257, 1500))
def test_every_kernel_on_odd_sizes(D, portable):
    """project, sincos, encode, actor_mean, critic_value, act and forward on odd D, n, m, N
    (around the SIMD width 16 and the blocks of 64 and 256) against the golden model."""
    rng = np.random.default_rng(7 * D + portable)
    for N, n, m in ((1, 1, 1), (3, 7, 3), (7, 3, 7), (17, 17, 1), (33, 1, 3)):
        if N * D > 20_000 and N > 3:
            continue
        S = rand_i16(rng, (N, n))
        H = rand_i16(rng, (n, D))
        B = rng.integers(0, 1 << 16, D).astype(np.uint16)
        sh = int(rng.integers(0, 32))
        th = q15.project(S, H, B, sh, portable=portable)
        np.testing.assert_array_equal(th, q.project(S, H, B, sh))
        c, s = q15.sincos(th, portable=portable)
        gc, gs = q.sincos(th)
        np.testing.assert_array_equal(c, gc)
        np.testing.assert_array_equal(s, gs)
        c2, s2 = q15.encode(S, H, B, sh, portable=portable)
        np.testing.assert_array_equal(c2, gc)
        np.testing.assert_array_equal(s2, gs)
        Ct = rand_i16(rng, (m, D))
        cf = rng.integers(1, 41, m).astype(np.int8)
        for X in (c, rand_i16(rng, (N, D))):           # table outputs, then any int16
            np.testing.assert_array_equal(q15.actor_mean(X, Ct, cf, portable=portable),
                                          q.actor_mean(X, Ct, cf))
            Mr, Mi = rand_i16(rng, D), rand_i16(rng, D)
            mf = int(rng.integers(1, 41))
            np.testing.assert_array_equal(q15.critic_value(X, s, Mr, Mi, mf, portable=portable),
                                          q.critic_value(X, s, Mr, Mi, mf))
        f = dict(obs_mean=rng.standard_normal(n), obs_inv_std=rng.uniform(0.1, 3, n),
                 obs_clip=10.0, s_frac=11, H_q=H, B_q=B, h_frac=21 - sh if sh <= 21 else 0,
                 Ct_q=Ct, c_frac=cf, M_re_q=rand_i16(rng, D), M_im_q=rand_i16(rng, D), m_frac=23)
        obs = rng.standard_normal((N, n)) * 5
        mu, V = q15.Q15Model(**f).act(obs, portable=portable)
        gmu, gV = q.golden_act(obs, **f)
        np.testing.assert_array_equal(mu, gmu)
        np.testing.assert_array_equal(V, gV)


@PATHS
def test_forward_of_any_int16_observation(portable):
    """hdpg_forward_q15 takes s_q as a fixed-point sensor gives it, -32768 included."""
    _, p = policy(n=5, D=257, m=3)
    m = model(p)
    for s_q in (np.full(5, -32768, np.int16), np.array([32767, -1, 0, 5, -32768], np.int16)):
        c, s = q.encode(s_q[None], p.H_q, p.B_q, p.phase_shift)
        mu, V = m.forward(s_q, portable=portable)
        np.testing.assert_array_equal(mu, q.actor_mean(c, p.Ct_q, p.c_frac)[0])
        assert V == q.critic_value(c, s, p.M_re_q, p.M_im_q, p.m_frac)[0]
    assert model(p, critic=False).forward(s_q)[1] is None


def test_kernel_errors_carry_the_c_status():
    _, p = policy(D=16, m=2)
    err = kernels.KernelError
    assert issubclass(err, ValueError)
    with pytest.raises(err) as e:
        model(p).act(np.full((1, 17), np.inf))
    assert e.value.status == kernels.STATUS_NONFINITE
    assert e.value.status_name == "HDPG_ERR_NONFINITE" and "NaN or inf" in str(e.value)
    X = np.zeros((2, 5), np.int16)
    with pytest.raises(err) as e:
        q15.actor_mean(X, np.zeros((3, 5), np.int16), np.zeros(3, np.int8))
    assert e.value.status == kernels.STATUS_VALUE and e.value.status_name == "HDPG_ERR_VALUE"
    f = p.fields()
    f["s_frac"] = 16
    with pytest.raises(err) as e:
        q15.Q15Model(**f)
    assert e.value.status == kernels.STATUS_VALUE
    with pytest.raises(ValueError, match="together"):
        q15.Q15Model(**dict(p.fields(), M_im_q=None))
    with pytest.raises(ValueError, match="no critic"):
        model(p, critic=False).act(np.zeros((1, 17)), V_out=np.empty(1, np.int32))
    with pytest.raises(TypeError, match="H_q must have dtype int16"):
        q15.Q15Model(**dict(p.fields(), H_q=p.H_q.astype(np.int32)))
