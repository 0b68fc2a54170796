# cython: language_level=3
"""Thin Cython layer over the float32 C kernels of csrc/ (see csrc/hdpg.h).

Every array argument is checked (type, dtype, shape, C-contiguity, and for
outputs writability) before any pointer is taken: a wrong input raises
TypeError (not an ndarray, wrong dtype) or ValueError (shape, layout, value),
never a crash. The C call itself runs with the GIL released. No algorithm
logic lives here: it is all in csrc/.

The actor model C is a D x m array. The kernels hold it as m model
hypervectors (Ct, m x D), which is the memory of a Fortran-ordered D x m
array: pass C in Fortran order (np.asfortranarray) to avoid a copy; a
C-ordered C is accepted and transposed into a temporary.
"""
import numpy as np
cimport numpy as cnp

from hdpg.chdpg cimport *

cnp.import_array()

__all__ = [
    "project", "encode", "sincos", "actor_mean", "critic_value", "critic_update",
    "actor_grad", "act", "has_openmp", "get_num_threads", "set_num_threads",
]

cdef int INT_MAX = 2147483647


cdef inline void _raise_status(hdpg_status st, str where) except *:
    if st != HDPG_OK:
        raise ValueError(f"{where}: {hdpg_status_str(st).decode()}")


cdef cnp.ndarray _check(str name, object a, int dtype, int ndim, bint writable=False):
    """Return `a` as an ndarray after checking dtype, ndim, layout, size."""
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray>a
    if cnp.PyArray_TYPE(arr) != dtype:
        want = "float32" if dtype == cnp.NPY_FLOAT32 else "float64"
        raise TypeError(f"{name} must have dtype {want}, got {arr.dtype}")
    if cnp.PyArray_NDIM(arr) != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {a.shape}")
    if not cnp.PyArray_IS_C_CONTIGUOUS(arr):
        raise ValueError(f"{name} must be C-contiguous")
    if writable and not cnp.PyArray_ISWRITEABLE(arr):
        raise ValueError(f"{name} must be writable")
    cdef int k
    for k in range(ndim):
        if arr.shape[k] == 0:
            raise ValueError(f"{name} must not be empty, got shape {a.shape}")
        if arr.shape[k] > INT_MAX:
            raise ValueError(f"{name} is too large, shape {a.shape}")
    return arr


cdef inline cnp.ndarray _f32(str name, object a, int ndim):
    return _check(name, a, cnp.NPY_FLOAT32, ndim, False)


cdef cnp.ndarray _out(str name, object a, tuple shape):
    """A writable C-contiguous float32 output of `shape`: `a`, checked, or a new one."""
    if a is None:
        return np.empty(shape, dtype=np.float32)
    cdef cnp.ndarray arr = _check(name, a, cnp.NPY_FLOAT32, len(shape), True)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return arr


cdef inline void _shape(str name, object a, tuple shape) except *:
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")


cdef cnp.ndarray _model_t(object C, Py_ssize_t D):
    """The m x D C-contiguous view (or copy) of the D x m actor model C."""
    if not cnp.PyArray_Check(C):
        raise TypeError(f"C must be a numpy.ndarray, got {type(C).__name__}")
    if cnp.PyArray_TYPE(<cnp.ndarray>C) != cnp.NPY_FLOAT32:
        raise TypeError(f"C must have dtype float32, got {C.dtype}")
    if C.ndim != 2 or C.shape[0] != D or C.shape[1] == 0:
        raise ValueError(f"C must have shape ({D}, m), got {C.shape}")
    if C.shape[1] > HDPG_MAX_ACT:
        raise ValueError(f"C has {C.shape[1]} actions, at most {HDPG_MAX_ACT} are supported")
    Ct = C.T
    if not Ct.flags.c_contiguous:
        if not C.flags.c_contiguous:
            raise ValueError("C must be contiguous (Fortran order avoids a copy)")
        Ct = np.ascontiguousarray(Ct)
    return Ct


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


def project(S, H, B, out=None):
    """P = S.H + B.  S (N, n), H (n, D), B (D,) float32 -> P (N, D)."""
    cdef cnp.ndarray s = _f32("S", S, 2), h = _f32("H", H, 2), b = _f32("B", B, 1)
    cdef int N = s.shape[0], n = s.shape[1], D = h.shape[1]
    _shape("H", h, (n, D)); _shape("B", b, (D,))
    cdef cnp.ndarray P = _out("out", out, (N, D))
    cdef const float[:, ::1] sv = s, hv = h
    cdef const float[::1] bv = b
    cdef float[:, ::1] pv = P
    cdef hdpg_status st
    with nogil:
        st = hdpg_project_f32(&pv[0, 0], &sv[0, 0], &hv[0, 0], &bv[0], N, n, D)
    _raise_status(st, "project")
    return P


def encode(S, H, B, cos_out=None, sin_out=None):
    """(cos P, sin P) with P = S.H + B, fused.  -> two (N, D) float32 arrays."""
    cdef cnp.ndarray s = _f32("S", S, 2), h = _f32("H", H, 2), b = _f32("B", B, 1)
    cdef int N = s.shape[0], n = s.shape[1], D = h.shape[1]
    _shape("H", h, (n, D)); _shape("B", b, (D,))
    cdef cnp.ndarray co = _out("cos_out", cos_out, (N, D))
    cdef cnp.ndarray so = _out("sin_out", sin_out, (N, D))
    cdef const float[:, ::1] sv = s, hv = h
    cdef const float[::1] bv = b
    cdef float[:, ::1] cv = co, snv = so
    cdef hdpg_status st
    with nogil:
        st = hdpg_encode_f32(&cv[0, 0], &snv[0, 0], &sv[0, 0], &hv[0, 0], &bv[0], N, n, D)
    _raise_status(st, "encode")
    return co, so


def sincos(x):
    """(cos x, sin x) of a 1-D float32 array, by the kernels' own vectorised routine."""
    cdef cnp.ndarray xa = _f32("x", x, 1)
    cdef int L = xa.shape[0]
    cdef cnp.ndarray c = np.empty(L, dtype=np.float32), s = np.empty(L, dtype=np.float32)
    cdef const float[::1] xv = xa
    cdef float[::1] cv = c, sv = s
    cdef hdpg_status st
    with nogil:
        st = hdpg_sincos_f32(&cv[0], &sv[0], &xv[0], L)
    _raise_status(st, "sincos")
    return c, s


def actor_mean(X, C, out=None):
    """mu = X.C.  X (N, D), C (D, m) float32 -> mu (N, m)."""
    cdef cnp.ndarray x = _f32("X", X, 2)
    cdef int N = x.shape[0], D = x.shape[1]
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = ct.shape[0]
    cdef cnp.ndarray mu = _out("out", out, (N, m))
    cdef const float[:, ::1] xv = x, ctv = ct
    cdef float[:, ::1] muv = mu
    cdef hdpg_status st
    with nogil:
        st = hdpg_actor_mean_f32(&muv[0, 0], &xv[0, 0], &ctv[0, 0], N, D, m)
    _raise_status(st, "actor_mean")
    return mu


def critic_value(cos_P, sin_P, M_re, M_im, out=None):
    """V = (cos P.M_re + sin P.M_im) / D.  -> V (N,) float32."""
    cdef cnp.ndarray c = _f32("cos_P", cos_P, 2), s = _f32("sin_P", sin_P, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    _shape("sin_P", s, (N, D))
    cdef cnp.ndarray mr = _f32("M_re", M_re, 1), mi = _f32("M_im", M_im, 1)
    _shape("M_re", mr, (D,)); _shape("M_im", mi, (D,))
    cdef cnp.ndarray V = _out("out", out, (N,))
    cdef const float[:, ::1] cv = c, sv = s
    cdef const float[::1] mrv = mr, miv = mi
    cdef float[::1] vv = V
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_value_f32(&vv[0], &cv[0, 0], &sv[0, 0], &mrv[0], &miv[0], N, D)
    _raise_status(st, "critic_value")
    return V


def critic_update(cos_P, sin_P, M_re, M_im, targets, double beta):
    """Paper eq. 6, sample by sample in the order given; updates M_re, M_im in place.

    For each i: delta = targets[i] - V_i; M += beta * delta * (cos P_i, sin P_i).
    beta must be finite and > 0 (beta = 1 moves V_i onto its target).
    """
    cdef cnp.ndarray c = _f32("cos_P", cos_P, 2), s = _f32("sin_P", sin_P, 2)
    cdef int N = c.shape[0], D = c.shape[1]
    _shape("sin_P", s, (N, D))
    cdef cnp.ndarray mr = _check("M_re", M_re, cnp.NPY_FLOAT32, 1, True)
    cdef cnp.ndarray mi = _check("M_im", M_im, cnp.NPY_FLOAT32, 1, True)
    _shape("M_re", mr, (D,)); _shape("M_im", mi, (D,))
    if np.shares_memory(mr, mi):
        raise ValueError("M_re and M_im must not overlap")
    cdef cnp.ndarray t = _f32("targets", targets, 1)
    _shape("targets", t, (N,))
    if not (beta > 0.0 and beta < float("inf")):
        raise ValueError(f"beta must be finite and > 0, got {beta}")
    cdef const float[:, ::1] cv = c, sv = s
    cdef float[::1] mrv = mr, miv = mi
    cdef const float[::1] tv = t
    cdef hdpg_status st
    with nogil:
        st = hdpg_critic_update_f32(&mrv[0], &miv[0], &cv[0, 0], &sv[0, 0], &tv[0],
                                    <float>beta, N, D)
    _raise_status(st, "critic_update")


def actor_grad(X, actions, logp_old, adv, C, sigma, double clip_eps,
               grad_out=None, logp_out=None, grad_log_sigma_out=None):
    """Clipped policy loss L and its analytic gradient w.r.t. C (SPEC.md).

    X (N, D), actions (N, m), logp_old (N,), adv (N,), C (D, m), sigma (m,) > 0.
    L = -(1/N) sum_t min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t),
    r_t = exp(logp_new_t - logp_old_t). Returns (grad, loss): grad (D, m) in
    Fortran order (grad_out, if given, must be a Fortran-ordered (D, m) float32
    array), loss a float. logp_out (N,) receives logp_new;
    grad_log_sigma_out (m,) receives dL/dlog sigma.
    """
    cdef cnp.ndarray x = _f32("X", X, 2)
    cdef int N = x.shape[0], D = x.shape[1]
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = ct.shape[0]
    cdef cnp.ndarray a = _f32("actions", actions, 2)
    _shape("actions", a, (N, m))
    cdef cnp.ndarray lo = _f32("logp_old", logp_old, 1), ad = _f32("adv", adv, 1)
    _shape("logp_old", lo, (N,)); _shape("adv", ad, (N,))
    cdef cnp.ndarray sg = _f32("sigma", sigma, 1)
    _shape("sigma", sg, (m,))
    if not np.all(sg > 0) or not np.all(np.isfinite(sg)):
        raise ValueError("sigma must be finite and > 0")
    if not (clip_eps >= 0.0 and clip_eps < float("inf")):
        raise ValueError(f"clip_eps must be finite and >= 0, got {clip_eps}")
    cdef cnp.ndarray gT
    if grad_out is None:
        gT = np.empty((m, D), dtype=np.float32)
    else:
        if not cnp.PyArray_Check(grad_out) or grad_out.shape != (D, m):
            raise ValueError(f"grad_out must be a ({D}, {m}) array")
        gT = _out("grad_out.T", grad_out.T, (m, D))
    cdef cnp.ndarray lpn = None if logp_out is None else _out("logp_out", logp_out, (N,))
    cdef cnp.ndarray gls = (None if grad_log_sigma_out is None
                            else _out("grad_log_sigma_out", grad_log_sigma_out, (m,)))
    cdef cnp.ndarray scratch = np.empty(hdpg_actor_grad_scratch_f32(N, m), dtype=np.float32)
    cdef const float[:, ::1] xv = x, av = a, ctv = ct
    cdef const float[::1] lov = lo, adv_ = ad, sgv = sg
    cdef float[:, ::1] gv = gT
    cdef float[::1] scv = scratch, lpv, glv
    cdef float *lp_ptr = NULL
    cdef float *gl_ptr = NULL
    if lpn is not None:
        lpv = lpn
        lp_ptr = &lpv[0]
    if gls is not None:
        glv = gls
        gl_ptr = &glv[0]
    cdef double loss = 0.0
    cdef hdpg_status st
    with nogil:
        st = hdpg_actor_grad_f32(&gv[0, 0], &loss, lp_ptr, gl_ptr, &scv[0],
                                 &xv[0, 0], &av[0, 0], &lov[0], &adv_[0], &ctv[0, 0],
                                 &sgv[0], <float>clip_eps, N, D, m)
    _raise_status(st, "actor_grad")
    return gT.T, loss


def act(obs, obs_mean, obs_inv_std, double obs_clip, H, B, C, M_re, M_im,
        s_out, cos_out, sin_out, mu_out, v_out):
    """The fused per-step path for K raw observations, into preallocated outputs.

    obs (K, n) float64; obs_mean, obs_inv_std (n,) float32; H (n, D), B (D,),
    C (D, m), M_re, M_im (D,) float32. Writes s_out (K, n) = clip((obs - mean)
    * inv_std, +-obs_clip), cos_out, sin_out (K, D) = cos, sin of s.H + B,
    mu_out (K, m) = cos.C and v_out (K,) = (cos.M_re + sin.M_im) / D.
    Raises ValueError if obs holds NaN or inf.
    """
    cdef cnp.ndarray o = _check("obs", obs, cnp.NPY_FLOAT64, 2)
    cdef int K = o.shape[0], n = o.shape[1]
    cdef cnp.ndarray h = _f32("H", H, 2)
    cdef int D = h.shape[1]
    _shape("H", h, (n, D))
    cdef cnp.ndarray mean = _f32("obs_mean", obs_mean, 1), istd = _f32("obs_inv_std", obs_inv_std, 1)
    _shape("obs_mean", mean, (n,)); _shape("obs_inv_std", istd, (n,))
    cdef cnp.ndarray b = _f32("B", B, 1)
    _shape("B", b, (D,))
    cdef cnp.ndarray ct = _model_t(C, D)
    cdef int m = ct.shape[0]
    cdef cnp.ndarray mr = _f32("M_re", M_re, 1), mi = _f32("M_im", M_im, 1)
    _shape("M_re", mr, (D,)); _shape("M_im", mi, (D,))
    cdef cnp.ndarray so = _out("s_out", s_out, (K, n))
    cdef cnp.ndarray co = _out("cos_out", cos_out, (K, D))
    cdef cnp.ndarray sno = _out("sin_out", sin_out, (K, D))
    cdef cnp.ndarray muo = _out("mu_out", mu_out, (K, m))
    cdef cnp.ndarray vo = _out("v_out", v_out, (K,))
    if not (obs_clip > 0.0):
        raise ValueError(f"obs_clip must be > 0, got {obs_clip}")
    cdef const double[:, ::1] ov = o
    cdef const float[:, ::1] hv = h, ctv = ct
    cdef const float[::1] meanv = mean, istdv = istd, bv = b, mrv = mr, miv = mi
    cdef float[:, ::1] sov = so, cov = co, snov = sno, muov = muo
    cdef float[::1] vov = vo
    cdef hdpg_status st
    with nogil:
        st = hdpg_act_f32(&muov[0, 0], &vov[0], &sov[0, 0], &cov[0, 0], &snov[0, 0],
                          &ov[0, 0], &meanv[0], &istdv[0], <float>obs_clip,
                          &hv[0, 0], &bv[0], &ctv[0, 0], &mrv[0], &miv[0], K, n, D, m)
    if st == HDPG_ERR_VALUE:
        raise ValueError("act: observation holds NaN or inf")
    _raise_status(st, "act")
