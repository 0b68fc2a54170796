# cython: language_level=3
"""Thin Cython layer over the int16 fixed-point kernels (csrc/hdpg_q15.h).

Each function checks its arguments (ndarray, exact dtype, shape) before any
pointer is taken: a wrong type or dtype raises TypeError, a wrong shape or an
out-of-range value raises ValueError, never a crash. Integer inputs must have
the exact dtype of their format (no silent casts: a float H is a bug);
observations may be any float dtype (converted to float64). Non-contiguous
inputs are copied. The C call runs with the GIL released. The arithmetic is
all in csrc/q15.c; hdpg/quant.py is its golden model.
"""
import numpy as np
cimport numpy as cnp
from libc.stdint cimport int8_t, int16_t, uint16_t, int32_t, uint32_t, int64_t

from hdpg.cq15 cimport *

cnp.import_array()

__all__ = ["cos_table", "quantize_obs", "project", "sincos", "encode", "actor_mean",
           "critic_value", "act", "Q15Model", "act_work_bytes"]

cdef long INT_MAX = 2147483647


cdef inline int _ok(hdpg_status st, str where) except -1:
    if st != HDPG_OK:
        raise ValueError(f"{where}: {hdpg_status_str(st).decode()}")
    return 0


def _arr(name, a, dtype, int ndim):
    """`a` as a C-contiguous ndarray of exactly `dtype` and `ndim` dimensions."""
    if not isinstance(a, np.ndarray):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(a).__name__}")
    if a.dtype != np.dtype(dtype):
        raise TypeError(f"{name} must have dtype {np.dtype(dtype).name}, got {a.dtype.name}")
    if a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty")
    if a.size > INT_MAX:
        raise ValueError(f"{name} is too large")
    return np.ascontiguousarray(a)


def _obs(name, a, int ndim):
    if not isinstance(a, np.ndarray):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(a).__name__}")
    if a.dtype.kind != "f":
        raise TypeError(f"{name} must be a float array, got {a.dtype.name}")
    return _arr(name, a.astype(np.float64, copy=False), np.float64, ndim)


def _int_in(name, v, lo, hi):
    v = int(v)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def cos_table():
    """The C cosine table (513 int16 entries), for comparison with hdpg.quant.cos_table()."""
    cdef int i
    out = np.empty(HDPG_Q15_LUT_SIZE + 1, np.int16)
    cdef int16_t[::1] o = out
    for i in range(HDPG_Q15_LUT_SIZE + 1):
        o[i] = hdpg_q15_cos_table[i]
    return out


def act_work_bytes(int n, int m):
    """Working memory of hdpg_act_q15 besides its outputs (bytes)."""
    return hdpg_act_q15_work_bytes(n, m)


def quantize_obs(obs, obs_mean, obs_inv_std, double obs_clip, int s_frac):
    """obs (N x n float) -> s_q (N x n int16, Q(s_frac))."""
    o = _obs("obs", obs, 2)
    mean = _obs("obs_mean", obs_mean, 1)
    inv = _obs("obs_inv_std", obs_inv_std, 1)
    cdef int N = o.shape[0], n = o.shape[1]
    if mean.shape[0] != n or inv.shape[0] != n:
        raise ValueError(f"obs_mean and obs_inv_std must have {n} values")
    _int_in("s_frac", s_frac, 0, 15)
    if not (np.isfinite(obs_clip) and obs_clip > 0):
        raise ValueError("obs_clip must be finite and > 0")
    out = np.empty((N, n), np.int16)
    cdef int16_t[:, ::1] so = out
    cdef const double[:, ::1] ov = o
    cdef const double[::1] mv = mean, iv = inv
    cdef hdpg_status st
    with nogil:
        st = hdpg_quantize_obs_q15(&so[0, 0], &ov[0, 0], &mv[0], &iv[0], obs_clip, s_frac, N, n)
    _ok(st, "quantize_obs")
    return out


def _phase_args(S_q, H_q, B_q, phase_shift):
    S = _arr("S_q", S_q, np.int16, 2)
    H = _arr("H_q", H_q, np.int16, 2)
    B = _arr("B_q", B_q, np.uint16, 1)
    if S.shape[1] != H.shape[0]:
        raise ValueError(f"S_q has {S.shape[1]} columns but H_q has {H.shape[0]} rows")
    if B.shape[0] != H.shape[1]:
        raise ValueError(f"B_q must have D = {H.shape[1]} values, got {B.shape[0]}")
    if S.shape[0] * H.shape[1] > INT_MAX:
        raise ValueError("N x D is too large")
    return S, H, B, _int_in("phase_shift", phase_shift, 0, 31)


def project(S_q, H_q, B_q, phase_shift):
    """theta (N x D uint32) = phase of S_q (N x n int16) through H_q (n x D), B_q (D)."""
    S, H, B, sh = _phase_args(S_q, H_q, B_q, phase_shift)
    cdef int N = S.shape[0], n = S.shape[1], D = H.shape[1], shv = sh
    out = np.empty((N, D), np.uint32)
    cdef uint32_t[:, ::1] t = out
    cdef const int16_t[:, ::1] sv = S, hv = H
    cdef const uint16_t[::1] bv = B
    cdef hdpg_status st
    with nogil:
        st = hdpg_project_q15(&t[0, 0], &sv[0, 0], &hv[0, 0], &bv[0], shv, N, n, D)
    _ok(st, "project")
    return out


def sincos(theta):
    """(cos_q, sin_q) int16 Q15 of a uint32 phase array (any shape)."""
    if not isinstance(theta, np.ndarray):
        raise TypeError(f"theta must be a numpy.ndarray, got {type(theta).__name__}")
    shape = theta.shape
    th = _arr("theta", theta.reshape(-1), np.uint32, 1)
    cdef int L = th.shape[0]
    c = np.empty(L, np.int16)
    s = np.empty(L, np.int16)
    cdef int16_t[::1] cv = c, sv = s
    cdef const uint32_t[::1] tv = th
    cdef hdpg_status st
    with nogil:
        st = hdpg_sincos_q15(&cv[0], &sv[0], &tv[0], L)
    _ok(st, "sincos")
    return c.reshape(shape), s.reshape(shape)


def encode(S_q, H_q, B_q, phase_shift):
    """(cos_q, sin_q), each N x D int16 Q15, fused projection + table."""
    S, H, B, sh = _phase_args(S_q, H_q, B_q, phase_shift)
    cdef int N = S.shape[0], n = S.shape[1], D = H.shape[1], shv = sh
    c = np.empty((N, D), np.int16)
    s = np.empty((N, D), np.int16)
    cdef int16_t[:, ::1] cv = c, snv = s
    cdef const int16_t[:, ::1] sv = S, hv = H
    cdef const uint16_t[::1] bv = B
    cdef hdpg_status st
    with nogil:
        st = hdpg_encode_q15(&cv[0, 0], &snv[0, 0], &sv[0, 0], &hv[0, 0], &bv[0], shv, N, n, D)
    _ok(st, "encode")
    return c, s


def actor_mean(X_q, Ct_q, c_frac):
    """mu_q (N x m int32 Q15.16) from X_q (N x D int16), Ct_q (m x D int16), c_frac (m int8)."""
    X = _arr("X_q", X_q, np.int16, 2)
    Ct = _arr("Ct_q", Ct_q, np.int16, 2)
    cf = _arr("c_frac", c_frac, np.int8, 1)
    cdef int N = X.shape[0], D = X.shape[1], m = Ct.shape[0]
    if Ct.shape[1] != D:
        raise ValueError(f"Ct_q must be m x {D}, got {Ct.shape}")
    if cf.shape[0] != m:
        raise ValueError(f"c_frac must have m = {m} values")
    if N * m > INT_MAX:
        raise ValueError("N x m is too large")
    out = np.empty((N, m), np.int32)
    cdef int32_t[:, ::1] o = out
    cdef const int16_t[:, ::1] xv = X, cv = Ct
    cdef const int8_t[::1] fv = cf
    cdef hdpg_status st
    with nogil:
        st = hdpg_actor_mean_q15(&o[0, 0], &xv[0, 0], &cv[0, 0], &fv[0], N, D, m)
    _ok(st, "actor_mean")
    return out


def critic_value(cos_q, sin_q, M_re_q, M_im_q, m_frac):
    """V_q (N int32 Q15.16) from cos_q, sin_q (N x D int16) and M_re_q, M_im_q (D int16)."""
    c = _arr("cos_q", cos_q, np.int16, 2)
    s = _arr("sin_q", sin_q, np.int16, 2)
    mr = _arr("M_re_q", M_re_q, np.int16, 1)
    mi = _arr("M_im_q", M_im_q, np.int16, 1)
    if s.shape != c.shape:
        raise ValueError(f"sin_q has shape {s.shape}, cos_q {c.shape}")
    cdef int N = c.shape[0], D = c.shape[1]
    if mr.shape[0] != D or mi.shape[0] != D:
        raise ValueError(f"M_re_q and M_im_q must have D = {D} values")
    cdef int mf = _int_in("m_frac", m_frac, -1000, 1000)
    out = np.empty(N, np.int32)
    cdef int32_t[::1] o = out
    cdef const int16_t[:, ::1] cv = c, sv = s
    cdef const int16_t[::1] rv = mr, iv = mi
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_value_q15(&o[0], &cv[0, 0], &sv[0, 0], &rv[0], &iv[0], mf, N, D)
    _ok(st, "critic_value")
    return out


cdef class Q15Model:
    """A QuantizedPolicy's arrays held for the C act path (hdpg_q15_model).

    Keeps references to the (checked, contiguous) arrays so the pointers in
    the C struct stay valid; ``act`` runs hdpg_act_q15.
    """
    cdef hdpg_q15_model model
    cdef object _keep
    cdef object _acc
    cdef readonly int n, D, m

    def __init__(self, policy, bint critic=True):
        H = _arr("H_q", policy.H_q, np.int16, 2)
        n, D = H.shape
        B = _arr("B_q", policy.B_q, np.uint16, 1)
        Ct = _arr("Ct_q", policy.Ct_q, np.int16, 2)
        m = Ct.shape[0]
        cf = _arr("c_frac", policy.c_frac, np.int8, 1)
        mr = _arr("M_re_q", policy.M_re_q, np.int16, 1)
        mi = _arr("M_im_q", policy.M_im_q, np.int16, 1)
        mean = _obs("obs_mean", policy.obs_mean, 1)
        inv = _obs("obs_inv_std", policy.obs_inv_std, 1)
        if (Ct.shape[1] != D or B.shape[0] != D or mr.shape[0] != D or mi.shape[0] != D
                or cf.shape[0] != m or mean.shape[0] != n or inv.shape[0] != n):
            raise ValueError("inconsistent shapes in the quantised model")
        self._keep = (H, B, Ct, cf, mr, mi, mean, inv)
        self._acc = np.empty(m + 1, np.int64)
        cdef const int16_t[:, ::1] hv = H, cv = Ct
        cdef const uint16_t[::1] bv = B
        cdef const int8_t[::1] fv = cf
        cdef const int16_t[::1] rv = mr, iv = mi
        cdef const double[::1] mv = mean, sv = inv
        self.n, self.D, self.m = n, D, m
        self.model.n, self.model.D, self.model.m = n, D, m
        self.model.s_frac = int(policy.s_frac)
        self.model.h_frac = int(policy.h_frac)
        self.model.m_frac = int(policy.m_frac)
        self.model.obs_clip = float(policy.obs_clip)
        self.model.c_frac = &fv[0]
        self.model.obs_mean = &mv[0]
        self.model.obs_inv_std = &sv[0]
        self.model.H = &hv[0, 0]
        self.model.B = &bv[0]
        self.model.Ct = &cv[0, 0]
        self.model.M_re = &rv[0] if critic else NULL
        self.model.M_im = &iv[0] if critic else NULL
        _ok(hdpg_q15_model_check(&self.model), "Q15Model")

    def act(self, obs, mu_out=None, V_out=None, s_out=None):
        """obs (K x n float) -> (mu_q K x m int32, V_q K int32); outputs may be given
        (writable C-contiguous arrays of exactly those shapes and dtypes).

        The per-step path: arguments are checked with the NumPy C API only
        (no Python attribute access), as in hdpg._kernels."""
        cdef cnp.ndarray o
        if (cnp.PyArray_Check(obs) and cnp.PyArray_TYPE(<cnp.ndarray>obs) == cnp.NPY_FLOAT64
                and cnp.PyArray_NDIM(<cnp.ndarray>obs) == 2
                and cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>obs)):
            o = <cnp.ndarray>obs
        else:
            o = _obs("obs", obs, 2)
        cdef cnp.npy_intp *dims = cnp.PyArray_DIMS(o)
        if dims[1] != self.n or dims[0] < 1 or dims[0] > INT_MAX:
            raise ValueError(f"obs must be K x {self.n} with K >= 1, got {(<object>o).shape}")
        cdef int K = <int>dims[0]
        cdef cnp.ndarray mu = _out("mu_out", mu_out, cnp.NPY_INT32, K, self.m)
        cdef cnp.ndarray V = _out("V_out", V_out, cnp.NPY_INT32, K, -1)
        cdef cnp.ndarray s = _out("s_out", s_out, cnp.NPY_INT16, K, self.n)
        cdef int32_t *vp = <int32_t *>cnp.PyArray_DATA(V) if self.model.M_re != NULL else NULL
        cdef int64_t *ap = <int64_t *>cnp.PyArray_DATA(<cnp.ndarray>self._acc)
        cdef hdpg_status st
        with nogil:
            st = hdpg_act_q15(<int32_t *>cnp.PyArray_DATA(mu), vp,
                              <int16_t *>cnp.PyArray_DATA(s), ap, &self.model,
                              <const double *>cnp.PyArray_DATA(o), K)
        _ok(st, "act")
        return mu, V


_DTYPE_NAMES = {cnp.NPY_INT32: "int32", cnp.NPY_INT16: "int16"}


cdef cnp.ndarray _out(str name, object a, int typenum, Py_ssize_t d0, Py_ssize_t d1):
    """A new array of shape (d0,) (d1 < 0) or (d0, d1), or `a` checked to be a
    writable C-contiguous array of exactly that shape and dtype (C API only)."""
    cdef int ndim = 1 if d1 < 0 else 2
    cdef cnp.npy_intp dims[2]
    if a is None:
        dims[0] = d0
        dims[1] = d1
        return cnp.PyArray_EMPTY(ndim, dims, typenum, 0)
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray>a
    if cnp.PyArray_TYPE(arr) != typenum:
        raise TypeError(f"{name} must have dtype {_DTYPE_NAMES[typenum]}, got {a.dtype.name}")
    shape = (<object>(d0,)) if d1 < 0 else (<object>(d0, d1))
    if (cnp.PyArray_NDIM(arr) != ndim or cnp.PyArray_DIMS(arr)[0] != d0
            or (d1 >= 0 and cnp.PyArray_DIMS(arr)[1] != d1)
            or not cnp.PyArray_IS_C_CONTIGUOUS(arr) or not cnp.PyArray_ISWRITEABLE(arr)):
        raise ValueError(f"{name} must be a writable C-contiguous array of shape {shape}")
    return arr


def act(policy, obs):
    """The int16 act path of a QuantizedPolicy on obs (K x n): (mu_q, V_q) int32 Q15.16."""
    cached = getattr(policy, "_q15_model", None)
    if cached is None:
        cached = Q15Model(policy)
        try:
            policy._q15_model = cached
        except AttributeError:
            pass
    return cached.act(obs)


def critic_update(W_re, W_im, cos_q, sin_q, R_q, int step_q, int w_frac, rows=None):
    """In place on W_re, W_im (D int32, M / D in Q(w_frac)): paper eq. 6 over the rows
    of cos_q, sin_q (N x D int16) with targets R_q (N int32 Q15.16), step_q = beta / D
    in Q30; rows (int64) is the visiting order (None: 0..N-1). See csrc/q15_train.c."""
    c = _arr("cos_q", cos_q, np.int16, 2)
    s = _arr("sin_q", sin_q, np.int16, 2)
    r = _arr("R_q", R_q, np.int32, 1)
    for name, w in (("W_re", W_re), ("W_im", W_im)):
        if not (isinstance(w, np.ndarray) and w.dtype == np.int32 and w.ndim == 1
                and w.flags.c_contiguous and w.flags.writeable):
            raise TypeError(f"{name} must be a writable C-contiguous int32 vector")
    if s.shape != c.shape:
        raise ValueError(f"sin_q has shape {s.shape}, cos_q {c.shape}")
    cdef int N = c.shape[0], D = c.shape[1]
    if W_re.shape[0] != D or W_im.shape[0] != D or r.shape[0] != N:
        raise ValueError("W_re, W_im must have D values and R_q N values")
    cdef const int64_t *rp = NULL
    cdef int n_rows = N
    cdef const int64_t[::1] rv
    if rows is not None:
        ro = np.ascontiguousarray(rows, np.int64)
        if ro.ndim != 1:
            raise ValueError("rows must be 1-D")
        n_rows = ro.shape[0]
        if n_rows == 0:
            return
        rv = ro
        rp = &rv[0]
    cdef int32_t[::1] wr = W_re, wi = W_im
    cdef const int16_t[:, ::1] cv = c, sv = s
    cdef const int32_t[::1] tv = r
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_update_q15(&wr[0], &wi[0], &cv[0, 0], &sv[0, 0], &tv[0], rp,
                                    step_q, w_frac, N, D, n_rows)
    _ok(st, "critic_update")
