# cython: language_level=3
"""Thin Cython layer over the int16 fixed-point kernels (csrc/hdpg_q15.h).

The same standard as hdpg._kernels, with the same checks (hdpg/_checks.pxi):
every array is checked with NumPy's C API before its pointer is taken and is
used in place, never converted or copied -- an integer input must have the
exact dtype of its format (a float H is a bug) and observations are float64.
Not an ndarray or a wrong dtype raises TypeError; a wrong shape, a
non-contiguous or empty array, a read-only output raise ValueError; a status
other than HDPG_OK from a kernel raises hdpg.kernels.KernelError (a
ValueError with the C status code, e.g. STATUS_NONFINITE for an observation
holding NaN or inf). Outputs are new arrays, or the caller's (``out=``...,
checked for dtype, shape, layout and writability). The C call runs with the
GIL released. The arithmetic is all in csrc/q15*.c; hdpg/q15/golden.py is its
golden model.

The batch kernels and the act path take ``portable=True`` to run the portable
C (the hdpg_<op>_q15_ref twins) instead of the fastest path of this CPU
(``simd_level()``): both give the same bits, and the tests check both.

The per-step act path is ``Q15Model``: a typed object built from the int16
arrays and exponents of a policy (the fields of hdpg_q15_model, by name), which
owns the C struct, keeps references to the arrays and checks them once, so
that ``Q15Model.act`` only checks the observation and the outputs.
"""
import numpy as np
cimport numpy as cnp
from libc.stdint cimport int8_t, int16_t, uint16_t, int32_t, uint32_t, int64_t

from hdpg.chdpg cimport *
from hdpg.cq15 cimport *

from hdpg._kernels import KernelError

cnp.import_array()

__all__ = ["cos_table", "simd_level", "SIMD_NONE", "SIMD_AVX2", "gen_projection",
           "quantize_obs", "project",
           "sincos", "encode", "actor_mean", "critic_value", "critic_update", "Q15Model",
           "Q15StepSampler",
           "act_work_bytes"]

include "_checks.pxi"

SIMD_NONE = HDPG_Q15_SIMD_NONE      # portable C
SIMD_AVX2 = HDPG_Q15_SIMD_AVX2      # x86-64 AVX2


cdef inline int16_t *_i16(cnp.ndarray a) noexcept nogil:
    return <int16_t *>cnp.PyArray_DATA(a)


cdef inline int32_t *_i32(cnp.ndarray a) noexcept nogil:
    return <int32_t *>cnp.PyArray_DATA(a)


cdef inline double *_f64(cnp.ndarray a) noexcept nogil:
    return <double *>cnp.PyArray_DATA(a)


def _follow_simd_path():
    """Run this extension's copy of the kernels on hdpg._kernels' SIMD path
    (hdpg.kernels.set_simd_path calls it; each extension links its own copy)."""
    from hdpg import _kernels
    hdpg_simd_set(_kernels.SIMD_PATHS.index(_kernels.simd_path()))


_follow_simd_path()


def simd_level():
    """The path the kernels run on this CPU without ``portable=True``: SIMD_AVX2 or
    SIMD_NONE (portable C)."""
    return hdpg_q15_simd_level()


def cos_table():
    """The C cosine table (513 int16 entries), for comparison with hdpg.q15.formats.cos_table()."""
    cdef int i
    out = np.empty(HDPG_Q15_LUT_SIZE + 1, np.int16)
    cdef int16_t[::1] o = out
    for i in range(HDPG_Q15_LUT_SIZE + 1):
        o[i] = hdpg_q15_cos_table[i]
    return out


def gen_projection(seed, int mult, int n, int D):
    """(H_q (n, D) int16, B_q (D,) uint16) of the generator's stream for a 32-bit seed
    (hdpg_gen_projection_q15; hdpg/q15/generator.py is its golden model)."""
    if not 0 <= seed < 2 ** 32:
        raise ValueError(f"seed must be in [0, 2^32), got {seed}")
    if n < 1 or D < 1:
        raise ValueError(f"n and D must be >= 1, got {n}, {D}")
    cdef uint32_t key = seed
    cdef cnp.ndarray H = _out("H_q", None, cnp.NPY_INT16, n, D)
    cdef cnp.ndarray B = _out("B_q", None, cnp.NPY_UINT16, D)
    cdef hdpg_status st
    with nogil:
        st = hdpg_gen_projection_q15(_i16(H), <uint16_t *>cnp.PyArray_DATA(B), key, mult, n, D)
    _raise_status(st, "gen_projection")
    return H, B


def act_work_bytes(int n, int m):
    """Working memory of hdpg_act_q15 besides its outputs (bytes)."""
    return hdpg_act_q15_work_bytes(n, m)


def quantize_obs(obs, obs_mean, obs_inv_std, double obs_clip, int s_frac, out=None):
    """obs (N, n) float64 -> s_q (N, n) int16 in Q(s_frac); obs_mean, obs_inv_std (n,)
    float64. KernelError: NaN or inf in obs (STATUS_NONFINITE), s_frac outside
    [0, 15] or obs_clip not finite and > 0 (STATUS_VALUE)."""
    cdef cnp.ndarray o = _check("obs", obs, cnp.NPY_FLOAT64, 2)
    cdef int N = o.shape[0], n = o.shape[1]
    cdef cnp.ndarray mean = _check("obs_mean", obs_mean, cnp.NPY_FLOAT64, 1)
    cdef cnp.ndarray inv = _check("obs_inv_std", obs_inv_std, cnp.NPY_FLOAT64, 1)
    _shape("obs_mean", mean, n)
    _shape("obs_inv_std", inv, n)
    cdef cnp.ndarray s = _out("out", out, cnp.NPY_INT16, N, n)
    cdef hdpg_status st
    with nogil:
        st = hdpg_quantize_obs_q15(_i16(s), _f64(o), _f64(mean), _f64(inv), obs_clip, s_frac, N, n)
    _raise_status(st, "quantize_obs")
    return s


cdef tuple _projection_inputs(S_q, H_q, B_q):
    """S_q (N, n) int16, H_q (n, D) int16 and B_q (D,) uint16, checked."""
    cdef cnp.ndarray S = _check("S_q", S_q, cnp.NPY_INT16, 2)
    cdef cnp.ndarray H = _check("H_q", H_q, cnp.NPY_INT16, 2)
    cdef cnp.ndarray B = _check("B_q", B_q, cnp.NPY_UINT16, 1)
    _shape("H_q", H, S.shape[1], H.shape[1])
    _shape("B_q", B, H.shape[1])
    return S, H, B


def project(S_q, H_q, B_q, int phase_shift, out=None, bint portable=False):
    """theta (N, D) uint32 = phase of S_q (N, n) int16 through H_q (n, D) int16 and
    B_q (D,) uint16, phase_shift = 32 - F_s - F_h in [0, 31]."""
    cdef cnp.ndarray S, H, B
    S, H, B = _projection_inputs(S_q, H_q, B_q)
    cdef int N = S.shape[0], n = S.shape[1], D = H.shape[1]
    cdef cnp.ndarray th = _out("out", out, cnp.NPY_UINT32, N, D)
    cdef uint32_t *tp = <uint32_t *>cnp.PyArray_DATA(th)
    cdef uint16_t *bp = <uint16_t *>cnp.PyArray_DATA(B)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_project_q15_ref(tp, _i16(S), _i16(H), bp, phase_shift, N, n, D)
        else:
            st = hdpg_project_q15(tp, _i16(S), _i16(H), bp, phase_shift, N, n, D)
    _raise_status(st, "project")
    return th


def sincos(theta, bint portable=False):
    """(cos_q, sin_q) int16 Q15 of a C-contiguous uint32 phase array of any shape."""
    if not cnp.PyArray_Check(theta):
        raise TypeError(f"theta must be a numpy.ndarray, got {type(theta).__name__}")
    cdef cnp.ndarray th = <cnp.ndarray>theta
    if cnp.PyArray_TYPE(th) != cnp.NPY_UINT32:
        raise TypeError(f"theta must have dtype uint32, got {theta.dtype}")
    if not cnp.PyArray_IS_C_CONTIGUOUS(th):
        raise ValueError("theta must be C-contiguous")
    cdef cnp.npy_intp L = cnp.PyArray_SIZE(th)
    if L == 0:
        raise ValueError(f"theta must not be empty, got shape {theta.shape}")
    if L > INT_MAX:
        raise ValueError(f"theta is too large, shape {theta.shape}")
    cdef cnp.ndarray c = cnp.PyArray_EMPTY(cnp.PyArray_NDIM(th), cnp.PyArray_DIMS(th),
                                           cnp.NPY_INT16, 0)
    cdef cnp.ndarray s = cnp.PyArray_EMPTY(cnp.PyArray_NDIM(th), cnp.PyArray_DIMS(th),
                                           cnp.NPY_INT16, 0)
    cdef uint32_t *tp = <uint32_t *>cnp.PyArray_DATA(th)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_sincos_q15_ref(_i16(c), _i16(s), tp, <int>L)
        else:
            st = hdpg_sincos_q15(_i16(c), _i16(s), tp, <int>L)
    _raise_status(st, "sincos")
    return c, s


def encode(S_q, H_q, B_q, int phase_shift, cos_out=None, sin_out=None, bint portable=False):
    """(cos_q, sin_q), each (N, D) int16 Q15: the projection and the table, fused."""
    cdef cnp.ndarray S, H, B
    S, H, B = _projection_inputs(S_q, H_q, B_q)
    cdef int N = S.shape[0], n = S.shape[1], D = H.shape[1]
    cdef cnp.ndarray c = _out("cos_out", cos_out, cnp.NPY_INT16, N, D)
    cdef cnp.ndarray s = _out("sin_out", sin_out, cnp.NPY_INT16, N, D)
    cdef uint16_t *bp = <uint16_t *>cnp.PyArray_DATA(B)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_encode_q15_ref(_i16(c), _i16(s), _i16(S), _i16(H), bp, phase_shift, N, n, D)
        else:
            st = hdpg_encode_q15(_i16(c), _i16(s), _i16(S), _i16(H), bp, phase_shift, N, n, D)
    _raise_status(st, "encode")
    return c, s


def actor_mean(X_q, Ct_q, c_frac, out=None, bint portable=False):
    """mu_q (N, m) int32 Q15.16 from X_q (N, D) int16, Ct_q (m, D) int16 and the column
    exponents c_frac (m,) int8 (each in [1, 40], else KernelError)."""
    cdef cnp.ndarray X = _check("X_q", X_q, cnp.NPY_INT16, 2)
    cdef int N = X.shape[0], D = X.shape[1]
    cdef cnp.ndarray Ct = _check("Ct_q", Ct_q, cnp.NPY_INT16, 2)
    cdef int m = Ct.shape[0]
    _shape("Ct_q", Ct, m, D)
    cdef cnp.ndarray cf = _check("c_frac", c_frac, cnp.NPY_INT8, 1)
    _shape("c_frac", cf, m)
    cdef cnp.ndarray mu = _out("out", out, cnp.NPY_INT32, N, m)
    cdef int8_t *fp = <int8_t *>cnp.PyArray_DATA(cf)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_actor_mean_q15_ref(_i32(mu), _i16(X), _i16(Ct), fp, N, D, m)
        else:
            st = hdpg_actor_mean_q15(_i32(mu), _i16(X), _i16(Ct), fp, N, D, m)
    _raise_status(st, "actor_mean")
    return mu


def critic_value(cos_q, sin_q, M_re_q, M_im_q, int m_frac, out=None, bint portable=False):
    """V_q (N,) int32 Q15.16 from cos_q, sin_q (N, D) int16 and M_re_q, M_im_q (D,) int16
    holding M / D in Q(m_frac), m_frac in [1, 40] (else KernelError)."""
    cdef cnp.ndarray c = _check("cos_q", cos_q, cnp.NPY_INT16, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    cdef cnp.ndarray s = _check("sin_q", sin_q, cnp.NPY_INT16, 2)
    _shape("sin_q", s, N, D)
    cdef cnp.ndarray mr = _check("M_re_q", M_re_q, cnp.NPY_INT16, 1)
    cdef cnp.ndarray mi = _check("M_im_q", M_im_q, cnp.NPY_INT16, 1)
    _shape("M_re_q", mr, D)
    _shape("M_im_q", mi, D)
    cdef cnp.ndarray V = _out("out", out, cnp.NPY_INT32, N)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_critic_value_q15_ref(_i32(V), _i16(c), _i16(s), _i16(mr), _i16(mi),
                                           m_frac, N, D)
        else:
            st = hdpg_critic_value_q15(_i32(V), _i16(c), _i16(s), _i16(mr), _i16(mi),
                                       m_frac, N, D)
    _raise_status(st, "critic_value")
    return V


def critic_update(cos_q, sin_q, W_re, W_im, R_q, int step_q, int w_frac, rows=None,
                  bint portable=False):
    """Paper eq. 6 in fixed point, in place on W_re, W_im (D,) int32 (M / D in Q(w_frac),
    w_frac in [1, 45]): for each visited row t of cos_q, sin_q (N, D) int16, with the
    target R_q[t] (R_q (N,) int32 Q15.16) and step_q = beta / D in Q30. The argument
    order of hdpg.kernels.critic_update. rows (int64, optional): the visiting order
    (rows[0], rows[1], ...; repeats allowed, every index in [0, N)), without copying
    the rows; None visits 0..N-1. portable: the portable C (the same bits). See
    csrc/q15_train.c."""
    cdef cnp.ndarray c = _check("cos_q", cos_q, cnp.NPY_INT16, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    cdef cnp.ndarray s = _check("sin_q", sin_q, cnp.NPY_INT16, 2)
    _shape("sin_q", s, N, D)
    cdef cnp.ndarray wr = _check("W_re", W_re, cnp.NPY_INT32, 1, True)
    cdef cnp.ndarray wi = _check("W_im", W_im, cnp.NPY_INT32, 1, True)
    _shape("W_re", wr, D)
    _shape("W_im", wi, D)
    if np.shares_memory(wr, wi):
        raise ValueError("W_re and W_im must not overlap")
    cdef cnp.ndarray r = _check("R_q", R_q, cnp.NPY_INT32, 1)
    _shape("R_q", r, N)
    cdef int count = N
    cdef const int64_t *rp = _rows(rows, &count)
    cdef hdpg_status st
    with nogil:
        if portable:
            st = hdpg_critic_update_q15_ref(_i32(wr), _i32(wi), _i16(c), _i16(s), _i32(r), rp,
                                            step_q, w_frac, N, D, count)
        else:
            st = hdpg_critic_update_q15(_i32(wr), _i32(wi), _i16(c), _i16(s), _i32(r), rp,
                                        step_q, w_frac, N, D, count)
    _raise_status(st, "critic_update",
                  f"rows must be in [0, {N})" if st == HDPG_ERR_VALUE and rp != NULL
                  and 1 <= w_frac <= 45 and step_q >= 0 else None)


cdef class Q15Model:
    """An int16 policy held for the C act path (hdpg_q15_model), from explicit arrays.

    Keyword arguments, the fields of hdpg_q15_model (and of QuantizedPolicy):
    obs_mean, obs_inv_std (n,) float64; obs_clip (> 0); s_frac (F_s); H_q (n, D)
    int16; B_q (D,) uint16; h_frac (F_h); Ct_q (m, D) int16; c_frac (m,) int8;
    M_re_q, M_im_q (D,) int16 and m_frac (F_m), or M_re_q = M_im_q = None for a
    model without critic (then ``act`` gives no V). A generated projection has
    H_q = B_q = None and gen_seed, gen_mult instead (hdpg_gen_projection_q15: the act
    path computes each element of H and B from its index). Every array is checked here,
    once, and used in place: the model keeps references to the arrays (no
    copies), so it sees later in-place writes to them; exponents are copied into
    the C struct. hdpg_q15_model_check's status is a KernelError.
    """
    cdef hdpg_q15_model model
    cdef object _keep
    cdef cnp.ndarray _acc
    cdef readonly int n, D, m
    cdef readonly bint has_critic

    def __init__(self, *, obs_mean, obs_inv_std, double obs_clip, int s_frac, H_q, B_q,
                 int h_frac, Ct_q, c_frac, M_re_q=None, M_im_q=None, m_frac=None,
                 gen_seed=None, gen_mult=None):
        cdef cnp.ndarray Ct = _check("Ct_q", Ct_q, cnp.NPY_INT16, 2)
        cdef int m = Ct.shape[0], D = Ct.shape[1]
        cdef cnp.ndarray H = None, B = None
        cdef int n = len(obs_mean)
        if (gen_seed is None) != (gen_mult is None):
            raise ValueError("gen_seed and gen_mult must be given together (or both None)")
        if gen_seed is None:
            H = _check("H_q", H_q, cnp.NPY_INT16, 2)
            n = H.shape[0]
            _shape("H_q", H, n, D)
            B = _check("B_q", B_q, cnp.NPY_UINT16, 1)
            _shape("B_q", B, D)
        elif H_q is not None or B_q is not None:
            raise ValueError("a generated projection has H_q = B_q = None")
        elif not 0 <= gen_seed < 2 ** 32:
            raise ValueError(f"gen_seed must be in [0, 2^32), got {gen_seed}")
        cdef cnp.ndarray cf = _check("c_frac", c_frac, cnp.NPY_INT8, 1)
        _shape("c_frac", cf, m)
        cdef cnp.ndarray mean = _check("obs_mean", obs_mean, cnp.NPY_FLOAT64, 1)
        cdef cnp.ndarray inv = _check("obs_inv_std", obs_inv_std, cnp.NPY_FLOAT64, 1)
        _shape("obs_mean", mean, n)
        _shape("obs_inv_std", inv, n)
        cdef cnp.ndarray mr = None, mi = None
        if (M_re_q is None) != (M_im_q is None):
            raise ValueError("M_re_q and M_im_q must be given together (or both None)")
        if M_re_q is not None:
            if m_frac is None:
                raise ValueError("m_frac is required with M_re_q, M_im_q")
            mr = _check("M_re_q", M_re_q, cnp.NPY_INT16, 1)
            mi = _check("M_im_q", M_im_q, cnp.NPY_INT16, 1)
            _shape("M_re_q", mr, D)
            _shape("M_im_q", mi, D)
        self._keep = (H, B, Ct, cf, mean, inv, mr, mi)
        self._acc = np.empty(m + 1, np.int64)
        self.n, self.D, self.m = n, D, m
        self.has_critic = mr is not None
        self.model.n, self.model.D, self.model.m = n, D, m
        self.model.s_frac = s_frac
        self.model.h_frac = h_frac
        self.model.m_frac = int(m_frac) if self.has_critic else HDPG_Q15_WFRAC_MIN
        self.model.obs_clip = obs_clip
        self.model.c_frac = <int8_t *>cnp.PyArray_DATA(cf)
        self.model.obs_mean = _f64(mean)
        self.model.obs_inv_std = _f64(inv)
        self.model.H = _i16(H) if H is not None else NULL
        self.model.B = <uint16_t *>cnp.PyArray_DATA(B) if B is not None else NULL
        self.model.gen_seed = gen_seed if gen_seed is not None else 0
        self.model.gen_mult = gen_mult if gen_mult is not None else 0
        self.model.Ct = _i16(Ct)
        self.model.M_re = _i16(mr) if self.has_critic else NULL
        self.model.M_im = _i16(mi) if self.has_critic else NULL
        _raise_status(hdpg_q15_model_check(&self.model), "Q15Model")

    @property
    def phase_shift(self):
        """32 - F_s - F_h: the left shift of the phase accumulator."""
        return 32 - self.model.s_frac - self.model.h_frac

    def act(self, obs, mu_out=None, V_out=None, s_out=None, bint portable=False):
        """obs (K, n) float64 -> (mu_q (K, m) int32, V_q (K,) int32), Q15.16 (V_q None
        without critic); s_out (K, n) int16 receives the quantised observation. Outputs
        may be given (writable C-contiguous arrays of exactly these shapes and dtypes).
        KernelError (STATUS_NONFINITE) when obs holds NaN or inf.

        The per-step path: only obs and the outputs are checked, with the NumPy C API."""
        cdef cnp.ndarray o = _check("obs", obs, cnp.NPY_FLOAT64, 2)
        cdef int K = o.shape[0]
        _shape("obs", o, K, self.n)
        cdef cnp.ndarray mu = _out("mu_out", mu_out, cnp.NPY_INT32, K, self.m)
        cdef cnp.ndarray s = _out("s_out", s_out, cnp.NPY_INT16, K, self.n)
        cdef cnp.ndarray V = None
        cdef int32_t *vp = NULL
        if self.has_critic:
            V = _out("V_out", V_out, cnp.NPY_INT32, K)
            vp = _i32(V)
        elif V_out is not None:
            raise ValueError("V_out given, but the model has no critic")
        cdef int64_t *ap = <int64_t *>cnp.PyArray_DATA(self._acc)
        cdef hdpg_status st
        with nogil:
            if portable:
                st = hdpg_act_q15_ref(_i32(mu), vp, _i16(s), ap, &self.model, _f64(o), K)
            else:
                st = hdpg_act_q15(_i32(mu), vp, _i16(s), ap, &self.model, _f64(o), K)
        _raise_status(st, "act")
        return mu, V

    def forward(self, s_q, bint portable=False):
        """One quantised observation s_q (n,) int16 (any int16, -32768 included: a board
        whose sensors are fixed-point skips the quantiser) -> (mu_q (m,) int32, V_q int
        or None without critic), Q15.16: hdpg_forward_q15."""
        cdef cnp.ndarray sq = _check("s_q", s_q, cnp.NPY_INT16, 1)
        _shape("s_q", sq, self.n)
        cdef cnp.ndarray mu = _out("mu", None, cnp.NPY_INT32, self.m)
        cdef int32_t V = 0
        cdef int32_t *vp = &V if self.has_critic else NULL
        cdef int64_t *ap = <int64_t *>cnp.PyArray_DATA(self._acc)
        cdef hdpg_status st
        with nogil:
            if portable:
                st = hdpg_forward_q15_ref(_i32(mu), vp, ap, &self.model, _i16(sq))
            else:
                st = hdpg_forward_q15(_i32(mu), vp, ap, &self.model, _i16(sq))
        _raise_status(st, "forward")
        return mu, (int(V) if self.has_critic else None)


cdef class Q15StepSampler(_StepRows):
    """The int16 collection step of one Q15Model over one rollout buffer, in C: what
    hdpg.forward.ViewSampler computes over the int16 forward pass with NumPy, in the
    same operations (the same bits), with every array checked once, here.

    ``sampler(t, obs)`` for the K observations obs (K, n) float64 of step t, rows
    r = t*stride + offset ... + K - 1: copies obs into raw_obs[r]; hdpg_act_encode_q15
    (mu_q, V_q, the quantised s_q and its encodings cos_q, sin_q: the phases of the
    forward pass, as hdpg_encode_q15 with the model's projection gives them); then, in
    the float32 buffer, s = s_q 2^-s_frac,
    cos = cos_q 2^-15, sin = sin_q 2^-15, mu = mu_q 2^-16, values = V_q 2^-16 (each
    exact or rounded once), actions = mu + noise and clipped = min(max(actions, low),
    high). KernelError (STATUS_NONFINITE) when obs holds NaN or inf."""
    cdef Q15Model model
    cdef cnp.ndarray mu_q, V_q, s_q, c_q, sn_q
    cdef float s_scale

    def __init__(self, Q15Model model, raw_obs, s, cos, sin, mu, values, actions,
                 noise, low, high, clipped, int stride=1, int offset=0):
        if not model.has_critic:
            raise ValueError("the sampler needs a model with its critic (V)")
        self.model = model
        self.n, self.D, self.m = model.n, model.D, model.m
        cdef int n = self.n, D = self.D, m = self.m
        self.s_scale = <float>(2.0 ** -model.model.s_frac)
        self._bind_rows(raw_obs, s, cos, sin, mu, values, actions, noise, low, high, clipped,
                        stride, offset)
        cdef int K = self.K
        self.mu_q = np.empty((K, m), np.int32)
        self.V_q = np.empty(K, np.int32)
        self.s_q = np.empty((K, n), np.int16)
        self.c_q = np.empty((K, D), np.int16)
        self.sn_q = np.empty((K, D), np.int16)

    def __call__(self, Py_ssize_t t, obs):
        cdef Py_ssize_t r = self._step_rows(t, obs)
        cdef int K = self.K, n = self.n, D = self.D, m = self.m
        cdef double *raw = _f64(self.raw) + r * n
        cdef float *so = <float *>cnp.PyArray_DATA(self.so) + r * n
        cdef float *co = <float *>cnp.PyArray_DATA(self.co) + r * D
        cdef float *sno = <float *>cnp.PyArray_DATA(self.sno) + r * D
        cdef float *muo = <float *>cnp.PyArray_DATA(self.muo) + r * m
        cdef float *vo = <float *>cnp.PyArray_DATA(self.vo) + r
        cdef float *acts = <float *>cnp.PyArray_DATA(self.acts) + r * m
        cdef const float *noise = <float *>cnp.PyArray_DATA(self.noise) + r * m
        cdef float *clipped = <float *>cnp.PyArray_DATA(self.clipped)
        cdef const float *low = <float *>cnp.PyArray_DATA(self.low)
        cdef const float *high = <float *>cnp.PyArray_DATA(self.high)
        cdef int32_t *mu_q = _i32(self.mu_q)
        cdef int32_t *V_q = _i32(self.V_q)
        cdef int16_t *s_q = _i16(self.s_q)
        cdef int16_t *c_q = _i16(self.c_q)
        cdef int16_t *sn_q = _i16(self.sn_q)
        cdef int64_t *acc = <int64_t *>cnp.PyArray_DATA(self.model._acc)
        cdef float cs = <float>(2.0 ** -15), ss = self.s_scale
        cdef double out_scale = 2.0 ** -16
        cdef Py_ssize_t i
        cdef hdpg_status st
        with nogil:
            st = hdpg_act_encode_q15(mu_q, V_q, s_q, c_q, sn_q, acc, &self.model.model, raw, K)
            if st == HDPG_OK:
                for i in range(K * D):
                    co[i] = <float>c_q[i] * cs
                    sno[i] = <float>sn_q[i] * cs
                for i in range(K * n):
                    so[i] = <float>s_q[i] * ss
                for i in range(K):
                    vo[i] = <float>(V_q[i] * out_scale)
                for i in range(K * m):
                    muo[i] = <float>(mu_q[i] * out_scale)
                _noise_and_clip(acts, clipped, muo, noise, low, high, K, m)
        _raise_status(st, "act")
