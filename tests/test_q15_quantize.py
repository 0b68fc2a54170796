"""The golden model (hdpg.q15.golden) against float math, its own definitions and the
bounds of docs/fixed-point.md; the quantiser (hdpg.q15.quantize); QuantizedPolicy's
construction and predict (its persistence is the model.npz and the export blob:
tests/test_export.py)."""
import math

import numpy as np
import pytest

import kernel_reference as ref
from hdpg.q15 import formats, golden as q
from hdpg.q15.policy import QuantizedPolicy
from hdpg.q15.quantize import frac_bits_for
from hdpg.q15.synthetic import random_model

TWO32 = 2.0 ** 32


def make_policy(n=17, D=301, m=6, seed=0, backend="numpy"):
    mdl = random_model(n=n, D=D, m=m, seed=seed)
    p = QuantizedPolicy.from_float(mdl["H"], mdl["B"], mdl["C"], mdl["M_re"], mdl["M_im"],
                                   mdl["obs_mean"], mdl["obs_inv_std"], 10.0, backend=backend)
    return mdl, p


def test_rshift_round_is_round_half_up():
    x = np.arange(-40, 41, dtype=np.int64)
    for s in (1, 2, 3):
        want = np.floor(x / 2.0 ** s + 0.5).astype(np.int64)
        np.testing.assert_array_equal(q.rshift_round(x, s), want)
    np.testing.assert_array_equal(q.rshift_round(x, 0), x)
    big = np.array([-(1 << 61), (1 << 61) - 1], np.int64)
    np.testing.assert_array_equal(q.rshift_round(big, 40), [-(1 << 21), 1 << 21])
    with pytest.raises(ValueError):
        q.rshift_round(x, -1)


def test_table_shape_range_and_symmetry():
    t = formats.cos_table().astype(np.int64)
    assert t.shape == (513,) and t[0] == t[512] == 32767
    assert t.max() == 32767 and t.min() == -32767
    np.testing.assert_array_equal(t[1:256], t[511:256:-1])        # cos(x) = cos(2pi - x)
    np.testing.assert_array_equal(t[:128], -t[256:128:-1])        # cos(pi - x) = -cos(x)
    assert np.abs(np.diff(t)).max() <= 403                        # product fits int32


def test_sincos_error_within_two_lsb():
    rng = np.random.default_rng(0)
    th = np.concatenate([rng.integers(0, 1 << 32, 400_000, dtype=np.uint64),
                         np.arange(0, 1 << 32, 1 << 14, dtype=np.uint64),     # every 2^-18 turn
                         np.array([0, 1 << 30, 1 << 31, 3 << 30, (1 << 32) - 1], np.uint64)])
    th = th.astype(np.uint32)
    c, s = q.sincos(th)
    ang = 2 * np.pi * th.astype(np.float64) / TWO32
    ec = np.abs(c - 32768 * np.cos(ang))
    es = np.abs(s - 32768 * np.sin(ang))
    assert ec.max() <= 1.5 and es.max() <= 1.5                   # bound: docs/fixed-point.md
    assert np.sqrt(np.mean(ec ** 2)) < 0.5
    assert c.min() >= -32767 and s.min() >= -32767


def test_project_is_exact_modular_phase():
    rng = np.random.default_rng(1)
    S = rng.integers(-32768, 32768, (5, 7)).astype(np.int16)
    H = rng.integers(-32768, 32768, (7, 9)).astype(np.int16)
    B = rng.integers(0, 1 << 16, 9).astype(np.uint16)
    for sh in (0, 4, 17, 31):
        th = q.project(S, H, B, sh)
        for i in range(5):
            for d in range(9):
                dot = sum(int(S[i, k]) * int(H[k, d]) for k in range(7))
                want = ((dot << sh) + (int(B[d]) << 16)) % (1 << 32)
                assert int(th[i, d]) == want


def test_quantize_obs_rounding_clip_and_errors():
    mean, inv = np.zeros(4), np.ones(4)
    obs = np.array([[0.5 / 2048, 1.5 / 2048, -0.5 / 2048, -2.5 / 2048],
                    [1e9, -1e9, 10.0, -10.0]])
    s = q.quantize_obs(obs, mean, inv, 10.0, 11)
    np.testing.assert_array_equal(s[0], [0, 2, 0, -2])          # half to even
    np.testing.assert_array_equal(s[1], [20480, -20480, 20480, -20480])
    s = q.quantize_obs(obs[1:], mean, inv, 100.0, 11)           # saturates at +-32767
    np.testing.assert_array_equal(s[0], [32767, -32767, 20480, -20480])
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError):
            q.quantize_obs(np.array([[0.0, bad, 0, 0]]), mean, inv, 10.0, 11)


def test_frac_bits_for_choice():
    assert frac_bits_for(10.0, 0, 15) == 11                     # 10 * 2^11 = 20480
    assert frac_bits_for(32767.0, 0, 15) == 0
    assert frac_bits_for(0.0, 1, 40) == 40
    assert frac_bits_for(1.0, 1, 40) == 14
    with pytest.raises(ValueError):
        frac_bits_for(40000.0, 1, 40)
    with pytest.raises(ValueError):
        frac_bits_for(np.inf, 1, 40)


def test_quantiser_scales_and_no_weight_saturation():
    mdl, p = make_policy()
    assert p.s_frac == 11 and p.phase_shift == 32 - p.s_frac - p.h_frac
    assert 1 <= p.phase_shift <= 31
    Ht = mdl["H"].astype(np.float64) / (2 * np.pi)
    assert np.abs(p.H_q).max() <= 32767 and np.abs(p.H_q).max() > 16383   # uses the range
    np.testing.assert_allclose(p.H_q * 2.0 ** -p.h_frac, Ht, atol=2.0 ** -(p.h_frac + 1) + 1e-12)
    C = mdl["C"].astype(np.float64)
    for j in range(C.shape[1]):
        assert 16383 < np.abs(p.Ct_q[j]).max() <= 32767
        np.testing.assert_allclose(p.Ct_q[j] * 2.0 ** -int(p.c_frac[j]), C[:, j],
                                   atol=2.0 ** -(int(p.c_frac[j]) + 1) + 1e-15)
    D = C.shape[0]
    np.testing.assert_allclose(p.M_re_q * 2.0 ** -p.m_frac, mdl["M_re"] / D,
                               atol=2.0 ** -(p.m_frac + 1) + 1e-12)
    b = mdl["B"].astype(np.float64) / (2 * np.pi) * 65536
    err = (p.B_q.astype(np.float64) - b + 32768) % 65536 - 32768
    assert np.abs(err).max() <= 0.5 + 1e-6


def test_int16_act_close_to_float():
    mdl, p = make_policy(D=1000)
    rng = np.random.default_rng(3)
    obs = mdl["obs_mean"] + rng.standard_normal((300, 17)) * np.sqrt(mdl["obs_var"]) * 3
    mu, V = p.forward(obs)
    _, _, _, mu_f, V_f = ref.act(obs, mdl["obs_mean"], mdl["obs_inv_std"], 10.0, mdl["H"],
                                 mdl["B"], mdl["C"], mdl["M_re"], mdl["M_im"])   # float64
    # |mu| ~ 0.35, |V| ~ 100: errors are set by the phase quantisation (docs/fixed-point.md)
    assert np.abs(mu - mu_f).max() < 2e-3 and np.sqrt(np.mean((mu - mu_f) ** 2)) < 3e-4
    assert np.abs(V - V_f).max() < 0.5 and np.sqrt(np.mean((V - V_f) ** 2)) < 0.1


def test_saturation_of_outputs():
    mdl, p = make_policy(D=64, m=2)
    p.Ct_q[:] = 32767                     # all weights at the top, F_c = 1: mu = 64 * 2^14
    p.c_frac[:] = 1
    c = np.full((1, 64), 32767, np.int16)
    mu = q.actor_mean(c, p.Ct_q, p.c_frac)
    assert 64 * 32767 * 32767 > formats.INT32_MAX      # the shift by F_c - 1 = 0 overflows
    assert (mu == formats.INT32_MAX).all()
    mu = q.actor_mean(-c, p.Ct_q, p.c_frac)
    assert (mu == formats.INT32_MIN).all()


def test_predict_single_and_batch_and_bounds():
    mdl, p = make_policy(D=17, m=3)
    obs = np.random.default_rng(0).standard_normal((3, 17))
    a = p.predict(obs)
    assert a.shape == (3, 3) and a.dtype == np.float32
    np.testing.assert_array_equal(p.predict(obs[1]), a[1])
    p.act_low, p.act_high = -np.full(3, 1e-3), np.full(3, 1e-3)
    assert np.abs(p.predict(obs, clip=True)).max() <= 1e-3
    with pytest.raises(ValueError):
        p.predict(obs[:, :5])
    with pytest.raises(ValueError):
        p.predict(obs, deterministic=False)


def test_from_arrays_uses_var_and_eps():
    mdl = random_model(n=5, D=20, m=2)
    arrays = {k: mdl[k] for k in ("H", "B", "C", "M_re", "M_im", "obs_mean", "obs_var")}
    p = QuantizedPolicy.from_arrays(arrays, 10.0, backend="numpy")
    np.testing.assert_array_equal(p.obs_inv_std, 1.0 / np.sqrt(mdl["obs_var"] + 1e-8))
    assert p.obs_clip == 10.0
    assert p.act_low is None


def test_quantiser_rejects_bad_models():
    mdl = random_model(n=3, D=8, m=2)
    args = [mdl[k] for k in ("H", "B", "C", "M_re", "M_im", "obs_mean", "obs_inv_std")]
    bad = [a.copy() for a in args]
    bad[2][0, 0] = np.nan
    with pytest.raises(ValueError):
        QuantizedPolicy.from_float(*bad, 10.0)
    with pytest.raises(ValueError):
        QuantizedPolicy.from_float(*args, math.inf)
    with pytest.raises(ValueError):
        QuantizedPolicy.from_float(args[0], args[1][:5], *args[2:], 10.0)
    big = [a.copy() for a in args]
    big[2][0, 0] = 1e5                      # |C| > 2^14: no int16 format with F_c >= 1
    with pytest.raises(ValueError):
        QuantizedPolicy.from_float(*big, 10.0)
