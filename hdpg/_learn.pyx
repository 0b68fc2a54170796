# cython: language_level=3
"""Thin Cython layer over the learner (csrc/hdpg_learn.h): one HDPG update in C.

The same standard as hdpg._kernels (hdpg/_checks.pxi): every array is checked
with NumPy's C API (type, dtype, shape, C layout, writability of what the update
changes) before its pointer is taken, and used in place. A status other than
HDPG_OK raises hdpg.kernels.KernelError. The C calls run with the GIL released,
so that :meth:`Learner.update` can run the critic's phase in a second thread
while the actor's runs (``parallel=True``, the same bits).

hdpg/update.py builds the state from a model's arrays and calls this.
"""
import threading
import time

import numpy as np
cimport numpy as cnp
from libc.stdint cimport uint8_t, int32_t, int64_t, uint64_t

from hdpg.chdpg cimport *
from hdpg.clearn cimport *

from hdpg._kernels import KernelError

cnp.import_array()

__all__ = ["Learner", "stats_merge", "gae", "rng_words", "rng_permutation", "rng_normal"]

include "_checks.pxi"

# The state arrays an update reads and writes: name -> (dtype, shape in n, m, D, K).
_STATE_ARRAYS = {
    "Ct": (cnp.NPY_FLOAT32, ("m", "D")), "adam_m": (cnp.NPY_FLOAT32, ("m", "D")),
    "adam_v": (cnp.NPY_FLOAT32, ("m", "D")), "log_sigma": (cnp.NPY_FLOAT64, ("m",)),
    "sigma": (cnp.NPY_FLOAT32, ("m",)), "sigma_m": (cnp.NPY_FLOAT64, ("m",)),
    "sigma_v": (cnp.NPY_FLOAT64, ("m",)), "steps": (cnp.NPY_INT64, (2,)),
    "obs_mean": (cnp.NPY_FLOAT64, ("n",)), "obs_var": (cnp.NPY_FLOAT64, ("n",)),
    "obs_count": (cnp.NPY_FLOAT64, (1,)), "obs_mean32": (cnp.NPY_FLOAT32, ("n",)),
    "obs_inv_std32": (cnp.NPY_FLOAT32, ("n",)), "ret_running": (cnp.NPY_FLOAT64, ("K",)),
    "ret_stats": (cnp.NPY_FLOAT64, (3,)), "rng": (cnp.NPY_UINT64, (2,)),
}
_CRITIC_ARRAYS = {False: (("M_re", "M_im"), cnp.NPY_FLOAT32),
                  True: (("W_re", "W_im"), cnp.NPY_INT32)}


cdef inline void *_d(cnp.ndarray a) noexcept nogil:
    return cnp.PyArray_DATA(a)


cdef cnp.ndarray _arr(str name, object a, int dtype, Py_ssize_t d0, Py_ssize_t d1=-1,
                      bint writable=False):
    cdef cnp.ndarray arr = _check(name, a, dtype, 1 if d1 < 0 else 2, writable)
    _shape(name, arr, d0, d1)
    return arr


cdef cnp.ndarray _flags(str name, object a, Py_ssize_t T, Py_ssize_t K):
    """A (T, K) bool or uint8 array as uint8 (a view: bool is one byte)."""
    if cnp.PyArray_Check(a) and (<cnp.ndarray>a).dtype == np.bool_:
        a = a.view(np.uint8)
    return _arr(name, a, cnp.NPY_UINT8, T, K)


def _status(hdpg_status st, str where):
    _raise_status(st, where)


cdef class Learner:
    """The update of one model's sizes and hyperparameters (hdpg_learn_config) and
    its scratch block. ``config`` is an HDPGConfig (or any object with its fields)."""

    cdef hdpg_learn_config cfg
    cdef cnp.ndarray _scratch_mem
    cdef void *scratch
    cdef readonly int n, m, D, K, T_max
    cdef readonly bint q15

    def __init__(self, config, int n, int m, int D, int K, int T_max):
        c = config
        self.cfg.n, self.cfg.m, self.cfg.D, self.cfg.K, self.cfg.T_max = n, m, D, K, T_max
        self.n, self.m, self.D, self.K, self.T_max = n, m, D, K, T_max
        self.q15 = c.precision == "int16"
        self.cfg.precision = HDPG_LEARN_Q15 if self.q15 else HDPG_LEARN_F32
        self.cfg.gamma, self.cfg.gae_lambda = c.gamma, c.gae_lambda
        self.cfg.critic_target = HDPG_TARGET_MC if c.critic_target == "mc" else HDPG_TARGET_GAE
        self.cfg.norm_adv = bool(c.norm_adv)
        self.cfg.reward_scale = c.reward_scale == "return_std"
        self.cfg.reward_clip = c.reward_clip
        self.cfg.normalize_obs = bool(c.normalize_obs)
        self.cfg.epochs, self.cfg.minibatch_size = c.epochs, c.minibatch_size
        self.cfg.clip_eps, self.cfg.lr, self.cfg.lr_sigma_power = c.clip_eps, c.lr, c.lr_sigma_power
        self.cfg.lr_anneal = bool(c.lr_anneal)
        self.cfg.optimizer = HDPG_OPT_SGD if c.optimizer == "sgd" else HDPG_OPT_ADAM
        self.cfg.adam_beta1, self.cfg.adam_beta2, self.cfg.adam_eps = (
            c.adam_beta1, c.adam_beta2, c.adam_eps)
        self.cfg.target_kl = c.target_kl
        self.cfg.sigma_mode = (HDPG_SIGMA_LEARNED if c.sigma_mode == "learned"
                               else HDPG_SIGMA_SCHEDULE)
        self.cfg.sigma_init, self.cfg.sigma_min = c.sigma_init, c.sigma_min
        self.cfg.sigma_half_life, self.cfg.log_sigma_lr = c.sigma_half_life, c.log_sigma_lr
        self.cfg.critic_epochs, self.cfg.critic_shuffle = c.critic_epochs, bool(c.critic_shuffle)
        self.cfg.critic_beta = c.critic_beta
        # the batch holds its encodings; the platform's libm (the reference test's)
        self.cfg.reencode = 0
        self.cfg.math = HDPG_MATH_LIBM
        _raise_status(hdpg_learn_check(&self.cfg), "Learner",
                      "the sizes or hyperparameters are out of range")
        cdef size_t nbytes = hdpg_learn_scratch_bytes(&self.cfg)
        self._scratch_mem = np.zeros(nbytes + 64, np.uint8)
        cdef size_t addr = <size_t>cnp.PyArray_DATA(self._scratch_mem)
        self.scratch = <void *>((addr + 63) // 64 * 64)

    cdef int _state(self, dict s, hdpg_learn_state *st) except -1:
        sizes = {"n": self.n, "m": self.m, "D": self.D, "K": self.K}
        cdef dict a = {}
        for name, (dtype, shape) in _STATE_ARRAYS.items():
            dims = [sizes.get(d, d) for d in shape]
            a[name] = _arr(name, s[name], dtype, dims[0], dims[1] if len(dims) > 1 else -1, True)
        names, dtype = _CRITIC_ARRAYS[self.q15]
        for name in names:
            a[name] = _arr(name, s[name], dtype, self.D, -1, True)
        st.Ct, st.adam_m, st.adam_v = <float *>_d(a["Ct"]), <float *>_d(a["adam_m"]), \
            <float *>_d(a["adam_v"])
        st.log_sigma, st.sigma = <double *>_d(a["log_sigma"]), <float *>_d(a["sigma"])
        st.sigma_m, st.sigma_v = <double *>_d(a["sigma_m"]), <double *>_d(a["sigma_v"])
        st.steps = <int64_t *>_d(a["steps"])
        st.obs_mean, st.obs_var = <double *>_d(a["obs_mean"]), <double *>_d(a["obs_var"])
        st.obs_count = <double *>_d(a["obs_count"])
        st.obs_mean32 = <float *>_d(a["obs_mean32"])
        st.obs_inv_std32 = <float *>_d(a["obs_inv_std32"])
        st.ret_running, st.ret_stats = <double *>_d(a["ret_running"]), \
            <double *>_d(a["ret_stats"])
        st.rng = <hdpg_rng *>_d(a["rng"])
        st.M_re = st.M_im = NULL
        st.W_re = st.W_im = NULL
        if self.q15:
            st.W_re, st.W_im = <int32_t *>_d(a["W_re"]), <int32_t *>_d(a["W_im"])
        else:
            st.M_re, st.M_im = <float *>_d(a["M_re"]), <float *>_d(a["M_im"])
        return 0

    cdef int _batch(self, buf, hdpg_batch *b, list keep) except -1:
        cdef int T = buf.T, K = self.K, n = self.n, m = self.m, D = self.D
        cdef Py_ssize_t N = <Py_ssize_t>T * K
        if buf.K != K or T < 1 or T > self.T_max:
            raise ValueError(f"the batch has {buf.T} steps of {buf.K} envs; this learner takes "
                             f"up to {self.T_max} steps of {K}")
        arrs = [_arr("cos", buf.cos, cnp.NPY_FLOAT32, N, D),
                _arr("sin", buf.sin, cnp.NPY_FLOAT32, N, D),
                _arr("actions", buf.actions, cnp.NPY_FLOAT32, N, m),
                _arr("logp", buf.logp, cnp.NPY_FLOAT32, N),
                _arr("values", buf.values, cnp.NPY_FLOAT32, N),
                _arr("rewards", buf.rewards, cnp.NPY_FLOAT64, T, K),
                _flags("terminated", buf.terminated, T, K),
                _flags("truncated", buf.truncated, T, K),
                _arr("trunc_values", buf.trunc_values, cnp.NPY_FLOAT64, T, K),
                _arr("last_values", buf.last_values, cnp.NPY_FLOAT64, K),
                _arr("raw_obs", buf.raw_obs, cnp.NPY_FLOAT64, N, n)]
        keep.extend(arrs)
        b.T = T
        b.cos_P = <float *>_d(arrs[0])
        b.sin_P = <float *>_d(arrs[1])
        b.actions = <float *>_d(arrs[2])
        b.logp = <float *>_d(arrs[3])
        b.values = <float *>_d(arrs[4])
        b.rewards = <double *>_d(arrs[5])
        b.terminated = <uint8_t *>_d(arrs[6])
        b.truncated = <uint8_t *>_d(arrs[7])
        b.trunc_values = <double *>_d(arrs[8])
        b.last_values = <double *>_d(arrs[9])
        b.raw_obs = <double *>_d(arrs[10])
        if not 0 <= buf.merged_rows <= N:
            raise ValueError(f"merged_rows must be in [0, {N}], got {buf.merged_rows}")
        b.merged_rows = buf.merged_rows
        b.S = b.H = b.B = NULL
        return 0

    def begin_batch(self, dict state, double steps):
        """σ for a batch collected after ``steps`` env steps (the schedule), in place."""
        cdef hdpg_learn_state st
        self._state(state, &st)
        _raise_status(hdpg_learn_begin_batch(&st, &self.cfg, steps), "begin_batch")

    def update(self, dict state, buf, double progress, bint parallel=False):
        """One update of the arrays of ``state`` (by name, as hdpg/update.py builds it)
        from the RolloutBuffer ``buf``; returns the update's diagnostics (a dict)."""
        if not 0.0 <= progress <= 1.0:
            raise ValueError(f"progress must be in [0, 1], got {progress}")
        cdef hdpg_learn_state st
        cdef hdpg_batch b
        cdef hdpg_learn_stats out
        cdef list keep = []
        self._state(state, &st)
        self._batch(buf, &b, keep)
        cdef hdpg_status s
        cdef double t0 = time.perf_counter()
        with nogil:
            s = hdpg_learn_prepare(&st, &self.cfg, &b, self.scratch, &out)
        _raise_status(s, "update (returns)")
        cdef double t1 = time.perf_counter()
        critic = _CriticPhase()
        critic.setup(self, &st, &b)
        if parallel:
            thread = threading.Thread(target=critic.run, name="hdpg-critic", daemon=True)
            thread.start()
        with nogil:
            s = hdpg_learn_actor(&st, &self.cfg, &b, self.scratch, progress, &out)
        cdef double t2 = time.perf_counter()
        if parallel:
            thread.join()
        else:
            critic.run()
        cdef double t3 = time.perf_counter()
        _raise_status(s, "update (actor)")
        _raise_status(<hdpg_status>critic.status, "update (critic)")
        with nogil:
            s = hdpg_learn_finish(&st, &self.cfg, &b, self.scratch, &out)
        _raise_status(s, "update (statistics)")
        stats = {"loss": out.loss, "approx_kl": out.approx_kl, "clip_frac": out.clip_frac,
                 "epochs": out.epochs, "lr": out.lr,
                 "explained_variance": out.explained_variance,
                 "explained_variance_fit": out.explained_variance_fit,
                 "returns_s": t1 - t0, "actor_s": t2 - t1, "critic_s": critic.seconds,
                 "critic_wait_s": t3 - t2, "update_s": time.perf_counter() - t0}
        if self.cfg.reward_scale:
            stats["reward_std"] = out.reward_std
        return stats


cdef class _CriticPhase:
    """hdpg_learn_critic on copies of the state and batch structs (for a thread)."""
    cdef hdpg_learn_state st
    cdef hdpg_batch b
    cdef Learner learner
    cdef public int status
    cdef public double seconds

    cdef void setup(self, Learner learner, hdpg_learn_state *st, hdpg_batch *b):
        self.learner, self.st, self.b = learner, st[0], b[0]

    def run(self):
        cdef double t = time.perf_counter()
        cdef hdpg_status s
        with nogil:
            s = hdpg_learn_critic(&self.st, &self.learner.cfg, &self.b, self.learner.scratch)
        self.status = <int>s
        self.seconds = time.perf_counter() - t


def stats_merge(mean, var, count, mean32, inv_std32, rows, double eps):
    """Merge ``rows`` (nb x n float64) into the running statistics mean, var (n),
    count (1) and refresh mean32, inv_std32 (n, float32), all in place
    (hdpg_stats_merge)."""
    cdef cnp.ndarray mu = _check("mean", mean, cnp.NPY_FLOAT64, 1, True)
    cdef int n = mu.shape[0]
    cdef cnp.ndarray va = _arr("var", var, cnp.NPY_FLOAT64, n, -1, True)
    cdef cnp.ndarray co = _arr("count", count, cnp.NPY_FLOAT64, 1, -1, True)
    cdef cnp.ndarray m32 = _arr("mean32", mean32, cnp.NPY_FLOAT32, n, -1, True)
    cdef cnp.ndarray s32 = _arr("inv_std32", inv_std32, cnp.NPY_FLOAT32, n, -1, True)
    if not cnp.PyArray_Check(rows) or rows.ndim != 2 or rows.shape[1] != n:
        raise ValueError(f"rows must be an (nb, {n}) array")
    if rows.shape[0] == 0:
        return
    cdef cnp.ndarray r = _check("rows", rows, cnp.NPY_FLOAT64, 2)
    cdef int nb = r.shape[0]
    cdef hdpg_status s
    with nogil:
        s = hdpg_stats_merge(<double *>_d(mu), <double *>_d(va), <double *>_d(co),
                             <float *>_d(m32), <float *>_d(s32), <double *>_d(r), eps, nb, n)
    _raise_status(s, "stats_merge")


def gae(rewards, values, terminated, truncated, trunc_values, last_values, double gamma,
        double lam):
    """(returns, advantages), float64 (T, K): hdpg_gae on one batch (values (T, K) float32)."""
    cdef cnp.ndarray r = _check("rewards", rewards, cnp.NPY_FLOAT64, 2)
    cdef int T = r.shape[0], K = r.shape[1]
    cdef cnp.ndarray v = _arr("values", values, cnp.NPY_FLOAT32, T, K)
    cdef cnp.ndarray te = _flags("terminated", terminated, T, K)
    cdef cnp.ndarray tr = _flags("truncated", truncated, T, K)
    cdef cnp.ndarray tv = _arr("trunc_values", trunc_values, cnp.NPY_FLOAT64, T, K)
    cdef cnp.ndarray lv = _arr("last_values", last_values, cnp.NPY_FLOAT64, K)
    cdef cnp.ndarray ret = np.empty((T, K), np.float64), adv = np.empty((T, K), np.float64)
    cdef hdpg_status s
    with nogil:
        s = hdpg_gae(<double *>_d(ret), <double *>_d(adv), <double *>_d(r), <float *>_d(v),
                     <uint8_t *>_d(te), <uint8_t *>_d(tr), <double *>_d(tv),
                     <double *>_d(lv), gamma, lam, T, K)
    _raise_status(s, "gae")
    return ret, adv


cdef hdpg_rng _rng_of(object state):
    cdef hdpg_rng g
    g.key, g.counter = int(state[0]), int(state[1])
    return g


def rng_words(state, int count):
    """``count`` words of the learner's generator from ``state`` = (key, counter), and the
    state after them: (uint64 array, (key, counter))."""
    cdef hdpg_rng g = _rng_of(state)
    out = np.empty(count, np.uint64)
    cdef uint64_t[::1] o = out
    cdef int i
    for i in range(count):
        o[i] = hdpg_rng_next(&g)
    return out, (int(g.key), int(g.counter))


def rng_permutation(state, int N):
    """A permutation of 0..N-1 as the learner draws it from ``state``, and the state after."""
    cdef hdpg_rng g = _rng_of(state)
    out = np.empty(N, np.int64)
    cdef int64_t[::1] o = out
    _raise_status(hdpg_rng_permutation(&o[0], &g, N), "rng_permutation")
    return out, (int(g.key), int(g.counter))


def rng_normal(state, int count):
    """``count`` standard normals of the learner's generator, and the state after."""
    cdef hdpg_rng g = _rng_of(state)
    out = np.empty(count, np.float64)
    cdef double[::1] o = out
    cdef int i
    for i in range(count):
        o[i] = hdpg_rng_normal(&g)
    return out, (int(g.key), int(g.counter))
