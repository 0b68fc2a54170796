"""The C learner (csrc/learn.c, returns.c, rng.c through hdpg._learn) against the NumPy
reference of hdpg/reference_update.py, update by update, on odd sizes and on a real batch.

The reference does what the C does in the same order, with IEEE float32/float64
arithmetic and the same libm exp/log (reference_update.py says how), so the bound
between the two is zero: every array of the state is compared bit for bit, the
float ones as the integer ones (the int16 critic's W, Adam's step counts, the
generator's counter).
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from hdpg import reference_update as ref
from hdpg import HDPG, _learn
from hdpg.kernels import KernelError
from hdpg.update import learn_state, make_learner

T, K, n, m, D = 37, 3, 5, 2, 29  # N = 111: minibatches of 28, 28, 28, 27


def random_batch(rng, int16=False):
    N = T * K
    S = rng.standard_normal((N, n))
    P = S @ (rng.standard_normal((n, D)) / 3) + rng.uniform(0, 2 * np.pi, D)
    if int16:  # the int16 trainer's buffer: cos_q 2^-15, exact in float32
        cos, sin = (np.rint(f(P) * 32767) / 32768 for f in (np.cos, np.sin))
    else:
        cos, sin = np.cos(P), np.sin(P)
    term = rng.random((T, K)) < 0.04
    trunc = (rng.random((T, K)) < 0.04) & ~term
    return SimpleNamespace(
        T=T, K=K, cos=cos.astype(np.float32), sin=sin.astype(np.float32),
        actions=rng.standard_normal((N, m)).astype(np.float32),
        logp=(rng.standard_normal(N) * 0.2 - 2.0).astype(np.float32),
        values=rng.standard_normal(N).astype(np.float32),
        rewards=rng.standard_normal((T, K)) * 3, terminated=term, truncated=trunc,
        trunc_values=np.where(trunc, rng.standard_normal((T, K)), 0.0),
        last_values=rng.standard_normal(K), raw_obs=S * 3 + 1, merged_rows=7)


def new_state(cfg, rng):
    st = dict(Ct=(rng.standard_normal((m, D)) * 0.05).astype(np.float32),
              adam_m=np.zeros((m, D), np.float32), adam_v=np.zeros((m, D), np.float32),
              log_sigma=np.full(m, math.log(cfg.sigma_init)),
              sigma=np.full(m, cfg.sigma_init, np.float32), sigma_m=np.zeros(m),
              sigma_v=np.zeros(m), steps=np.zeros(2, np.int64), obs_mean=np.zeros(n),
              obs_var=np.ones(n), obs_count=np.zeros(1), obs_mean32=np.zeros(n, np.float32),
              obs_inv_std32=np.ones(n, np.float32), ret_running=np.zeros(K),
              ret_stats=np.array([0.0, 1.0, 0.0]), rng=np.array([2 ** 63 + 12345, 0], np.uint64))
    if cfg.precision == "int16":
        st.update(W_re=np.zeros(D, np.int32), W_im=np.zeros(D, np.int32))
    else:
        st.update(M_re=np.zeros(D, np.float32), M_im=np.zeros(D, np.float32))
    return st


def assert_same_state(c, r):
    assert set(c) == set(r)
    for name in c:
        np.testing.assert_array_equal(c[name], r[name], err_msg=name)


OPTIONS = {
    "defaults": {},
    "reward scaling": dict(reward_scale="return_std", reward_clip=0.7),
    "learned sigma, mc targets": dict(sigma_mode="learned", critic_target="mc"),
    "paper: sgd, raw advantages, trajectory order": dict(
        optimizer="sgd", lr=1e-3, norm_adv=False, critic_shuffle=False, lr_sigma_power=2.0),
    "target_kl stops early": dict(target_kl=1e-4),
    "no normaliser, no anneal": dict(normalize_obs=False, lr_anneal=False, gae_lambda=1.0),
    "int16": dict(precision="int16"),
    "int16, reward scaling": dict(precision="int16", reward_scale="return_std"),
}


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
@pytest.mark.parametrize("name", list(OPTIONS))
def test_updates_match_the_reference_bit_for_bit(name, parallel):
    cfg = ref.config(epochs=4, minibatch_size=28, critic_epochs=3, **OPTIONS[name])
    rng = np.random.default_rng(len(name))
    int16 = cfg.precision == "int16"
    state_c = new_state(cfg, rng)
    state_r = ref.copy_state(state_c)
    learner = _learn.Learner(cfg, n, m, D, K, T)
    for u in range(3):  # the state carries over: Adam's moments, the statistics, the stream
        b = random_batch(rng, int16)
        learner.begin_batch(state_c, 1000.0 * u)
        ref.begin_batch(state_r, cfg, 1000.0 * u)
        out_c = learner.update(state_c, b, 0.2 * u, parallel=parallel)
        out_r = ref.update(state_r, b, cfg, 0.2 * u, int16)
        assert_same_state(state_c, state_r)
        for key, value in out_r.items():
            assert out_c[key] == value or (math.isnan(value) and math.isnan(out_c[key])), key
    if cfg.target_kl:
        assert out_c["epochs"] < cfg.epochs
    assert (state_c["steps"][0] == 0) == (cfg.optimizer == "sgd")
    assert state_c["rng"][1] > 0


@pytest.mark.parametrize("precision", ["float32", "int16"])
def test_an_update_on_a_real_batch_matches_the_reference(precision):
    """A HalfCheetah batch as `hdpg train` collects it (the env's episode ends, the
    normaliser's statistics, 1000 steps), one update each way."""
    from hdpg import training
    model = HDPG("HalfCheetah-v4", seed=3, dim=64, update_every=1000, precision=precision,
                 reward_scale="return_std")
    model.learn(1000)  # one update: the statistics and Adam are under way
    learner = make_learner(model, 1000)
    buf = model.collector.make_buffer(1000)
    assert training.collect_rollouts(model, learner, buf, [False])
    state_c = learn_state(model)
    state_r = ref.copy_state(state_c)
    cfg = ref.config(**model.config.to_dict())
    out_c = learner.update(state_c, buf, 0.5, parallel=True)
    out_r = ref.update(state_r, buf, cfg, 0.5, precision == "int16")
    assert_same_state({k: np.asarray(v) for k, v in state_c.items()}, state_r)
    assert out_c["explained_variance_fit"] == out_r["explained_variance_fit"]


def test_the_generator_is_its_numpy_twin():
    state = (0xDEADBEEF12345678, 41)
    words, after = _learn.rng_words(state, 1000)
    twin = ref.Rng(state)
    np.testing.assert_array_equal(words, twin.words(1000))
    assert after == twin.state() == (state[0], 1041)
    for N in (1, 2, 3, 111, 3000):
        perm, _ = _learn.rng_permutation(state, N)
        np.testing.assert_array_equal(perm, ref.Rng(state).permutation(N))
        np.testing.assert_array_equal(np.sort(perm), np.arange(N))


def test_the_generators_orders_and_normals_are_uniform_and_normal():
    """Each position of a 3-element shuffle takes each value a third of the time; the
    normals have mean 0, std 1 (loose: 20,000 draws)."""
    state, counts = (7, 0), np.zeros((3, 3))
    for _ in range(3000):
        perm, state = _learn.rng_permutation(state, 3)
        counts[np.arange(3), perm] += 1
    np.testing.assert_allclose(counts / 3000, 1 / 3, atol=0.03)
    z, _ = _learn.rng_normal((9, 0), 20000)
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.03


def test_stats_merge_gives_the_population_statistics_of_all_rows():
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((500, 4)) * [1, 10, 0.1, 3] + [0, 5, -2, 100]
    mean, var, count = np.zeros(4), np.ones(4), np.zeros(1)
    m32, s32 = np.zeros(4, np.float32), np.ones(4, np.float32)
    r_mean, r_var, r_count = mean.copy(), var.copy(), 0.0
    for part in np.array_split(rows, [1, 50, 51, 300]):
        _learn.stats_merge(mean, var, count, m32, s32, np.ascontiguousarray(part), 1e-8)
        r_mean, r_var, r_count = ref.stats_merge(r_mean, r_var, r_count, part)
    np.testing.assert_array_equal(mean, r_mean)
    np.testing.assert_array_equal(var, r_var)
    assert count[0] == r_count == 500
    np.testing.assert_allclose(mean, rows.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(var, rows.var(axis=0), rtol=1e-10)
    np.testing.assert_array_equal(s32, (1 / np.sqrt(var + 1e-8)).astype(np.float32))


def test_gae_is_the_reference_on_every_kind_of_end():
    rng = np.random.default_rng(1)
    b = random_batch(rng)
    values = b.values.reshape(T, K)
    ret, adv = _learn.gae(b.rewards, values, b.terminated, b.truncated, b.trunc_values,
                          b.last_values, 0.97, 0.9)
    r_ret, r_adv = ref.gae(b.rewards, values, b.terminated, b.truncated, b.trunc_values,
                           b.last_values, 0.97, 0.9)
    np.testing.assert_array_equal(ret, r_ret)
    np.testing.assert_array_equal(adv, r_adv)


def test_sigma_schedule_halves_and_floors():
    cfg = ref.config()
    learner = _learn.Learner(cfg, n, m, D, K, T)
    st = new_state(cfg, np.random.default_rng(0))
    for steps, want in ((0, 0.6), (300_000, 0.3), (10 ** 8, 0.05)):
        learner.begin_batch(st, steps)
        np.testing.assert_allclose(st["sigma"], want, rtol=1e-7)
        np.testing.assert_allclose(np.exp(st["log_sigma"]), want, rtol=1e-12)


def test_bad_inputs_raise_value_or_type_errors():
    cfg = ref.config()
    learner = _learn.Learner(cfg, n, m, D, K, T)
    rng = np.random.default_rng(0)
    st, b = new_state(cfg, rng), random_batch(rng)
    with pytest.raises(TypeError, match="Ct must have dtype float32"):
        learner.update({**st, "Ct": st["Ct"].astype(np.float64)}, b, 0.0)
    with pytest.raises(ValueError, match="obs_mean must have shape"):
        learner.update({**st, "obs_mean": np.zeros(n + 1)}, b, 0.0)
    with pytest.raises(ValueError, match="writable"):
        ro = st["M_re"].copy()
        ro.flags.writeable = False
        learner.update({**st, "M_re": ro}, b, 0.0)
    with pytest.raises(ValueError, match="progress"):
        learner.update(st, b, 1.5)
    long = SimpleNamespace(**{**vars(b), "T": T + 1})
    with pytest.raises(ValueError, match="this learner takes up to"):
        learner.update(st, long, 0.0)
    with pytest.raises(ValueError, match="cos must have shape"):
        learner.update(st, SimpleNamespace(**{**vars(b), "cos": b.cos[:, :-1].copy()}), 0.0)
    with pytest.raises(KernelError, match="out of range"):
        _learn.Learner(ref.config(minibatch_size=0), n, m, D, K, T)
    with pytest.raises(KernelError, match="out of range"):
        _learn.Learner(ref.config(precision="int16"), n, m, 40000, K, T)
