# cython: language_level=3
"""Thin Cython layer over the float32 C kernels of csrc/ (see csrc/hdpg.h).

Every array argument is checked with NumPy's C API (type, dtype, shape,
C-contiguity, and for outputs writability) before its data pointer is taken: a wrong input raises
TypeError (not an ndarray, wrong dtype) or ValueError (shape, layout, value),
never a crash; a status other than HDPG_OK from a kernel raises KernelError
(a ValueError carrying the C status code). The checks are shared with
hdpg/_q15.pyx (hdpg/_checks.pxi). The C call itself runs with the GIL
released. No algorithm logic lives here: it is all in csrc/.

The actor model C is a D x m array. The kernels hold it as m model
hypervectors (Ct, m x D), which is the memory of a Fortran-ordered D x m
array: pass C in Fortran order (np.asfortranarray) to avoid a copy; a
C-ordered C is accepted and transposed into a temporary.
"""
import numpy as np
cimport numpy as cnp
from libc.stdint cimport int64_t

from hdpg.chdpg cimport *

cnp.import_array()

__all__ = [
    "project", "encode", "sincos", "actor_mean", "critic_value", "critic_update",
    "actor_grad", "act", "StepSampler", "has_openmp", "get_num_threads", "set_num_threads",
    "SIMD_PATHS", "simd_path", "simd_supported", "set_simd_path", "KernelError", "STATUS_OK", "STATUS_NULL", "STATUS_SIZE", "STATUS_VALUE",
    "STATUS_FORMAT", "STATUS_CHECKSUM", "STATUS_NONFINITE",
]

# The hdpg_status codes (csrc/hdpg.h), as KernelError.status holds them.
STATUS_OK = HDPG_OK
STATUS_NULL = HDPG_ERR_NULL
STATUS_SIZE = HDPG_ERR_SIZE
STATUS_VALUE = HDPG_ERR_VALUE
STATUS_FORMAT = HDPG_ERR_FORMAT
STATUS_CHECKSUM = HDPG_ERR_CHECKSUM
STATUS_NONFINITE = HDPG_ERR_NONFINITE


class KernelError(ValueError):
    """A C kernel (float32 or int16) returned a status other than HDPG_OK.

    ``status`` is the hdpg_status code (one of the STATUS_* constants),
    ``status_name`` its C name (e.g. "HDPG_ERR_NONFINITE"); the message is
    "<function>: <what went wrong>". A ValueError, so ``except ValueError``
    catches it as before.
    """

    def __init__(self, status, message):
        super().__init__(message)
        self.status = int(status)
        self.status_name = STATUS_NAMES.get(self.status, f"unknown status {self.status}")

    def __reduce__(self):          # picklable (worker processes) despite two arguments
        return (type(self), (self.status, str(self)))


include "_checks.pxi"


cdef inline cnp.ndarray _f32(str name, object a, int ndim):
    return _check(name, a, cnp.NPY_FLOAT32, ndim, False)


cdef inline cnp.ndarray _out32(str name, object a, Py_ssize_t d0, Py_ssize_t d1=-1):
    return _out(name, a, cnp.NPY_FLOAT32, d0, d1)


cdef inline float *_p(cnp.ndarray a) noexcept nogil:
    return <float *>cnp.PyArray_DATA(a)


cdef cnp.ndarray _model_t(object C, Py_ssize_t D):
    """Memory of the D x m actor model C in the kernels' Ct (m x D) layout:
    C itself when it is Fortran-ordered, else a transposed copy."""
    if not cnp.PyArray_Check(C):
        raise TypeError(f"C must be a numpy.ndarray, got {type(C).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray>C
    if cnp.PyArray_TYPE(arr) != cnp.NPY_FLOAT32:
        raise TypeError(f"C must have dtype float32, got {C.dtype}")
    if cnp.PyArray_NDIM(arr) != 2 or cnp.PyArray_DIMS(arr)[0] != D or cnp.PyArray_DIMS(arr)[1] == 0:
        raise ValueError(f"C must have shape ({D}, m), got {C.shape}")
    if cnp.PyArray_DIMS(arr)[1] > HDPG_MAX_ACT:
        raise ValueError(f"C has {C.shape[1]} actions, at most {HDPG_MAX_ACT} are supported")
    if cnp.PyArray_IS_F_CONTIGUOUS(arr):
        return arr
    if not cnp.PyArray_IS_C_CONTIGUOUS(arr):
        raise ValueError("C must be contiguous (Fortran order avoids a copy)")
    return np.asfortranarray(C)


cdef inline int _m(cnp.ndarray Ct):
    return <int>cnp.PyArray_DIMS(Ct)[1]


def has_openmp():
    """True when the kernels were compiled with OpenMP."""
    return bool(hdpg_has_openmp())


def get_num_threads():
    """Threads the OpenMP kernels use (1 without OpenMP)."""
    return hdpg_get_num_threads()


def set_num_threads(int n):
    """Set the OpenMP thread count of the kernels (n >= 1; no-op without OpenMP)."""
    if n < 1:
        raise ValueError(f"number of threads must be >= 1, got {n}")
    _raise_status(hdpg_set_num_threads(n), "set_num_threads")


# ---- SIMD paths (csrc/hdpg.h): every path gives the same bits --------------------
SIMD_PATHS = tuple(hdpg_simd_name(p).decode() for p in range(HDPG_SIMD_COUNT))


def simd_path():
    """The SIMD path the kernels run: "default" (SSE2 on x86-64; the only path
    elsewhere), "avx2" or "avx512". The widest this CPU has, unless the
    environment variable HDPG_SIMD (read at import) or set_simd_path chose another."""
    return SIMD_PATHS[hdpg_simd_get()]


def simd_supported():
    """The SIMD paths this build can run on this CPU (a tuple of names)."""
    return tuple(name for p, name in enumerate(SIMD_PATHS) if hdpg_simd_supported(p))


def set_simd_path(name):
    """Run the float32 kernels (and the int16 kernels' AVX2 path, which needs
    "avx2" or wider) on the SIMD path `name`. All paths give the same bits;
    this is for benchmarks and tests. ValueError for a path this CPU or build
    cannot run (never an illegal instruction)."""
    if name not in SIMD_PATHS:
        raise ValueError(f"unknown SIMD path {name!r}: the paths are {', '.join(SIMD_PATHS)}")
    cdef int p = SIMD_PATHS.index(name)
    if hdpg_simd_set(p) != HDPG_OK:
        raise ValueError(f"SIMD path {name!r} is not supported here: this CPU and build "
                         f"support {', '.join(simd_supported())}")
    import sys
    # hdpg._q15 links its own copy of the C library: keep it on the same path. (While
    # hdpg._q15 is still importing it has no _follow_simd_path yet; it calls it itself.)
    follow = getattr(sys.modules.get("hdpg._q15"), "_follow_simd_path", None)
    if follow is not None:
        follow()


def _simd_from_env():
    import os
    name = os.environ.get("HDPG_SIMD", "").strip().lower()
    if name:
        try:
            set_simd_path(name)
        except ValueError as e:
            raise RuntimeError(f"HDPG_SIMD={name}: {e}") from None


_simd_from_env()


def project(S, H, B, out=None):
    """P = S.H + B.  S (N, n), H (n, D), B (D,) float32 -> P (N, D)."""
    cdef cnp.ndarray s = _f32("S", S, 2), h = _f32("H", H, 2), b = _f32("B", B, 1)
    cdef int N = s.shape[0], n = s.shape[1], D = h.shape[1]
    _shape("H", h, n, D)
    _shape("B", b, D)
    cdef cnp.ndarray P = _out32("out", out, N, D)
    cdef hdpg_status st
    with nogil:
        st = hdpg_project_f32(_p(P), _p(s), _p(h), _p(b), N, n, D)
    _raise_status(st, "project")
    return P


def encode(S, H, B, cos_out=None, sin_out=None):
    """(cos P, sin P) with P = S.H + B, fused.  -> two (N, D) float32 arrays."""
    cdef cnp.ndarray s = _f32("S", S, 2), h = _f32("H", H, 2), b = _f32("B", B, 1)
    cdef int N = s.shape[0], n = s.shape[1], D = h.shape[1]
    _shape("H", h, n, D)
    _shape("B", b, D)
    cdef cnp.ndarray co = _out32("cos_out", cos_out, N, D)
    cdef cnp.ndarray so = _out32("sin_out", sin_out, N, D)
    cdef hdpg_status st
    with nogil:
        st = hdpg_encode_f32(_p(co), _p(so), _p(s), _p(h), _p(b), N, n, D)
    _raise_status(st, "encode")
    return co, so


def sincos(x):
    """(cos x, sin x) of a 1-D float32 array, by the kernels' own vectorised routine."""
    cdef cnp.ndarray xa = _f32("x", x, 1)
    cdef int L = xa.shape[0]
    cdef cnp.ndarray c = _out32("c", None, L), s = _out32("s", None, L)
    cdef hdpg_status st
    with nogil:
        st = hdpg_sincos_f32(_p(c), _p(s), _p(xa), L)
    _raise_status(st, "sincos")
    return c, s


def actor_mean(X, C, out=None):
    """mu = X.C.  X (N, D), C (D, m) float32 -> mu (N, m)."""
    cdef cnp.ndarray x = _f32("X", X, 2)
    cdef int N = x.shape[0], D = x.shape[1]
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = _m(ct)
    cdef cnp.ndarray mu = _out32("out", out, N, m)
    cdef hdpg_status st
    with nogil:
        st = hdpg_actor_mean_f32(_p(mu), _p(x), _p(ct), N, D, m)
    _raise_status(st, "actor_mean")
    return mu


def critic_value(cos_P, sin_P, M_re, M_im, out=None):
    """V = (cos P.M_re + sin P.M_im) / D.  -> V (N,) float32."""
    cdef cnp.ndarray c = _f32("cos_P", cos_P, 2), s = _f32("sin_P", sin_P, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    _shape("sin_P", s, N, D)
    cdef cnp.ndarray mr = _f32("M_re", M_re, 1), mi = _f32("M_im", M_im, 1)
    _shape("M_re", mr, D)
    _shape("M_im", mi, D)
    cdef cnp.ndarray V = _out32("out", out, N)
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_value_f32(_p(V), _p(c), _p(s), _p(mr), _p(mi), N, D)
    _raise_status(st, "critic_value")
    return V


def critic_update(cos_P, sin_P, M_re, M_im, targets, double beta, rows=None):
    """Paper eq. 6, sample by sample in the order given; updates M_re, M_im in place.

    For each i: delta = targets[i] - V_i; M += beta * delta * (cos P_i, sin P_i).
    beta must be finite and > 0 (beta = 1 moves V_i onto its target).
    rows (int64, optional): visit rows rows[0], rows[1], ... instead of 0..N-1
    (e.g. a fresh permutation per epoch), without copying them; repeats allowed,
    every index in [0, N).
    """
    cdef cnp.ndarray c = _f32("cos_P", cos_P, 2), s = _f32("sin_P", sin_P, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    _shape("sin_P", s, N, D)
    cdef cnp.ndarray mr = _check("M_re", M_re, cnp.NPY_FLOAT32, 1, True)
    cdef cnp.ndarray mi = _check("M_im", M_im, cnp.NPY_FLOAT32, 1, True)
    _shape("M_re", mr, D)
    _shape("M_im", mi, D)
    if np.shares_memory(mr, mi):
        raise ValueError("M_re and M_im must not overlap")
    cdef cnp.ndarray t = _f32("targets", targets, 1)
    _shape("targets", t, N)
    if not (beta > 0.0 and beta < float("inf")):
        raise ValueError(f"beta must be finite and > 0, got {beta}")
    cdef int count = N
    cdef const int64_t *rp = _rows(rows, &count)
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_update_f32(_p(mr), _p(mi), _p(c), _p(s), _p(t), rp, <float>beta,
                                    N, D, count)
    _raise_status(st, "critic_update",
                  f"rows must be in [0, {N})" if st == HDPG_ERR_VALUE else None)


def actor_grad(X, actions, logp_old, adv, C, sigma, double clip_eps,
               grad_out=None, logp_out=None, grad_log_sigma_out=None, rows=None):
    """Clipped policy loss L and its analytic gradient w.r.t. C (docs/algorithm.md, "The contract").

    X (N, D), actions (N, m), logp_old (N,), adv (N,), C (D, m), sigma (m,) > 0.
    L = -(1/N) sum_t min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t),
    r_t = exp(logp_new_t - logp_old_t). Returns (grad, loss): grad (D, m) in
    Fortran order (grad_out, if given, must be a Fortran-ordered (D, m) float32
    array), loss a float. logp_out (T,) receives logp_new;
    grad_log_sigma_out (m,) receives dL/dlog sigma.
    rows (int64, optional): take the T samples rows[0..T-1] of the N rows of
    X, actions, logp_old, adv (a minibatch without copying); T = N without it.
    """
    cdef cnp.ndarray x = _f32("X", X, 2)
    cdef int N = x.shape[0], D = x.shape[1]
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = _m(ct)
    cdef cnp.ndarray a = _f32("actions", actions, 2)
    _shape("actions", a, N, m)
    cdef cnp.ndarray lo = _f32("logp_old", logp_old, 1), ad = _f32("adv", adv, 1)
    _shape("logp_old", lo, N)
    _shape("adv", ad, N)
    cdef cnp.ndarray sg = _f32("sigma", sigma, 1)
    _shape("sigma", sg, m)
    if not np.all(np.isfinite(sg)) or not np.all(sg > 0):
        raise ValueError("sigma must be finite and > 0")
    if not (clip_eps >= 0.0 and clip_eps < float("inf")):
        raise ValueError(f"clip_eps must be finite and >= 0, got {clip_eps}")
    cdef cnp.ndarray gT
    if grad_out is None:
        gT = _out32("grad", None, m, D)
    else:
        if not cnp.PyArray_Check(grad_out) or grad_out.shape != (D, m):
            raise ValueError(f"grad_out must be a ({D}, {m}) array")
        gT = _out32("grad_out.T (grad_out in Fortran order)", grad_out.T, m, D)
    cdef int T = N
    cdef const int64_t *rp = _rows(rows, &T)
    cdef float *lp_ptr = NULL
    cdef float *gl_ptr = NULL
    if logp_out is not None:
        lp_ptr = _p(_out32("logp_out", logp_out, T))
    if grad_log_sigma_out is not None:
        gl_ptr = _p(_out32("grad_log_sigma_out", grad_log_sigma_out, m))
    cdef cnp.ndarray scratch = _out32("scratch", None, hdpg_actor_grad_scratch_f32(T, m))
    cdef double loss = 0.0
    cdef hdpg_status st
    with nogil:
        st = hdpg_actor_grad_f32(_p(gT), &loss, lp_ptr, gl_ptr, _p(scratch), _p(x), _p(a),
                                 _p(lo), _p(ad), _p(ct), _p(sg), rp, T, <float>clip_eps,
                                 N, D, m)
    _raise_status(st, "actor_grad",
                  f"rows must be in [0, {N})" if st == HDPG_ERR_VALUE and rp != NULL else None)
    return gT.T, loss


def act(obs, obs_mean, obs_inv_std, double obs_clip, H, B, C, M_re, M_im,
        s_out, cos_out, sin_out, mu_out, v_out):
    """The fused per-step path for K raw observations, into preallocated outputs.

    obs (K, n) float64; obs_mean, obs_inv_std (n,) float32; H (n, D), B (D,),
    C (D, m), M_re, M_im (D,) float32. Writes s_out (K, n) = clip((obs - mean)
    * inv_std, +-obs_clip), cos_out, sin_out (K, D) = cos, sin of s.H + B,
    mu_out (K, m) = cos.C and v_out (K,) = (cos.M_re + sin.M_im) / D.
    Raises KernelError (status STATUS_NONFINITE) if obs holds NaN or inf.
    """
    cdef cnp.ndarray o = _check("obs", obs, cnp.NPY_FLOAT64, 2)
    cdef int K = o.shape[0], n = o.shape[1]
    cdef cnp.ndarray h = _f32("H", H, 2)
    cdef int D = h.shape[1]
    _shape("H", h, n, D)
    cdef cnp.ndarray mean = _f32("obs_mean", obs_mean, 1), istd = _f32("obs_inv_std", obs_inv_std, 1)
    _shape("obs_mean", mean, n)
    _shape("obs_inv_std", istd, n)
    cdef cnp.ndarray b = _f32("B", B, 1)
    _shape("B", b, D)
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = _m(ct)
    cdef cnp.ndarray mr = _f32("M_re", M_re, 1), mi = _f32("M_im", M_im, 1)
    _shape("M_re", mr, D)
    _shape("M_im", mi, D)
    cdef cnp.ndarray so = _out32("s_out", s_out, K, n)
    cdef cnp.ndarray co = _out32("cos_out", cos_out, K, D)
    cdef cnp.ndarray sno = _out32("sin_out", sin_out, K, D)
    cdef cnp.ndarray muo = _out32("mu_out", mu_out, K, m)
    cdef cnp.ndarray vo = _out32("v_out", v_out, K)
    if not (obs_clip > 0.0):
        raise ValueError(f"obs_clip must be > 0, got {obs_clip}")
    cdef hdpg_status st
    with nogil:
        st = hdpg_act_f32(_p(muo), _p(vo), _p(so), _p(co), _p(sno),
                          <const double *>cnp.PyArray_DATA(o), _p(mean), _p(istd),
                          <float>obs_clip, _p(h), _p(b), _p(ct), _p(mr), _p(mi), K, n, D, m)
    _raise_status(st, "act")


cdef class StepSampler(_StepRows):
    """The collection step of one model over one rollout buffer, with every array
    checked once, here, instead of at every step (the checks of :func:`act` cost
    about as much as its arithmetic at D = 1500).

    ``sampler(t, obs)`` for the K observations obs (K, n) float64 (or (n,) when
    K = 1) of step t, rows r = t*stride + offset ... + K - 1 of the buffer's
    arrays: copies obs into raw_obs[r], runs :func:`act` into s, cos, sin, mu
    and values [r], then actions[r] = mu[r] + noise[r] and clipped (K, m) =
    min(max(actions[r], low), high): what hdpg.collect.step_loop did with
    NumPy, in the same float32 operations (the same bits). The arrays are read
    and written in place (a normaliser merged during the batch is seen at the
    next step); C must be Fortran-ordered, so that Ct is a view of it.
    Raises KernelError (status STATUS_NONFINITE) if obs holds NaN or inf.
    """
    cdef cnp.ndarray mean, istd, h, b, ct, mr, mi
    cdef float clip

    def __init__(self, obs_mean, obs_inv_std, double obs_clip, H, B, C, M_re, M_im,
                 raw_obs, s, cos, sin, mu, values, actions, noise, low, high, clipped,
                 int stride=1, int offset=0):
        self.h = _f32("H", H, 2)
        self.n, self.D = self.h.shape[0], self.h.shape[1]
        cdef int n = self.n, D = self.D
        self.mean = _f32("obs_mean", obs_mean, 1)
        self.istd = _f32("obs_inv_std", obs_inv_std, 1)
        _shape("obs_mean", self.mean, n)
        _shape("obs_inv_std", self.istd, n)
        self.b = _f32("B", B, 1)
        _shape("B", self.b, D)
        if not (cnp.PyArray_Check(C) and cnp.PyArray_IS_F_CONTIGUOUS(<cnp.ndarray>C)):
            raise ValueError("C must be a Fortran-ordered ndarray (the sampler reads it in place)")
        self.ct = _model_t(C, D)
        self.m = _m(self.ct)
        self.mr = _f32("M_re", M_re, 1)
        self.mi = _f32("M_im", M_im, 1)
        _shape("M_re", self.mr, D)
        _shape("M_im", self.mi, D)
        if not (obs_clip > 0.0):
            raise ValueError(f"obs_clip must be > 0, got {obs_clip}")
        self.clip = <float>obs_clip
        self._bind_rows(raw_obs, s, cos, sin, mu, values, actions, noise, low, high, clipped,
                        stride, offset)

    def __call__(self, Py_ssize_t t, obs):
        cdef Py_ssize_t r = self._step_rows(t, obs)
        cdef int K = self.K, n = self.n, D = self.D, m = self.m
        cdef double *raw = <double *>cnp.PyArray_DATA(self.raw) + r * n
        cdef float *mu = _p(self.muo) + r * m
        cdef float *a = _p(self.acts) + r * m
        cdef const float *z = _p(self.noise) + r * m
        cdef float *c = _p(self.clipped)
        cdef const float *lo = _p(self.low)
        cdef const float *hi = _p(self.high)
        cdef hdpg_status st
        with nogil:
            st = hdpg_act_f32(mu, _p(self.vo) + r, _p(self.so) + r * n, _p(self.co) + r * D,
                              _p(self.sno) + r * D, raw, _p(self.mean), _p(self.istd),
                              self.clip, _p(self.h), _p(self.b), _p(self.ct), _p(self.mr),
                              _p(self.mi), K, n, D, m)
            if st == HDPG_OK:
                _noise_and_clip(a, c, mu, z, lo, hi, K, m)
        _raise_status(st, "act")
