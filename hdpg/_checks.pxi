# The argument checks and the status -> exception mapping shared by the two
# Cython wrappers (included by hdpg/_kernels.pyx and hdpg/_q15.pyx, which
# cimport numpy as cnp, call cnp.import_array(), cimport the hdpg_status
# declarations of chdpg.pxd and define or import KernelError before this file).
#
# Every array argument is checked with NumPy's C API (type, dtype, ndim,
# C layout, size, and for outputs writability) before its data pointer is
# taken; nothing is converted or copied:
#   not an ndarray, wrong dtype          -> TypeError
#   wrong ndim or shape, not C-contiguous,
#   empty, too large, read-only output   -> ValueError
#   a non-OK status from a C kernel      -> KernelError (a ValueError)
# Pure C-API checks: the per-step act paths validate up to 14 arrays, and
# Python attribute access (or typed-memoryview acquisition) per array would
# cost microseconds of a ~3-5 us step (measured: 3.1 us of wrapper overhead).

cdef Py_ssize_t INT_MAX = 2147483647

_DTYPE_NAMES = {
    cnp.NPY_FLOAT32: "float32", cnp.NPY_FLOAT64: "float64", cnp.NPY_INT64: "int64",
    cnp.NPY_INT32: "int32", cnp.NPY_UINT32: "uint32", cnp.NPY_INT16: "int16",
    cnp.NPY_UINT16: "uint16", cnp.NPY_INT8: "int8",
}

# hdpg_status codes of csrc/hdpg.h by value, with their C names.
STATUS_NAMES = {
    HDPG_OK: "HDPG_OK", HDPG_ERR_NULL: "HDPG_ERR_NULL", HDPG_ERR_SIZE: "HDPG_ERR_SIZE",
    HDPG_ERR_VALUE: "HDPG_ERR_VALUE", HDPG_ERR_FORMAT: "HDPG_ERR_FORMAT",
    HDPG_ERR_CHECKSUM: "HDPG_ERR_CHECKSUM", HDPG_ERR_NONFINITE: "HDPG_ERR_NONFINITE",
}


cdef int _raise_status(hdpg_status st, str where, str message=None) except -1:
    """KernelError(st, "where: <hdpg_status_str or message>") unless st is HDPG_OK."""
    if st != HDPG_OK:
        if message is None:
            message = hdpg_status_str(st).decode()
        raise KernelError(<int>st, f"{where}: {message}")
    return 0


cdef cnp.ndarray _check(str name, object a, int dtype, int ndim, bint writable=False):
    """`a` as an ndarray after checking type, dtype, ndim, C layout and size."""
    if not cnp.PyArray_Check(a):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray>a
    if cnp.PyArray_TYPE(arr) != dtype:
        raise TypeError(f"{name} must have dtype {_DTYPE_NAMES.get(dtype, dtype)}, "
                        f"got {a.dtype}")
    if cnp.PyArray_NDIM(arr) != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {a.shape}")
    if not cnp.PyArray_IS_C_CONTIGUOUS(arr):
        raise ValueError(f"{name} must be C-contiguous")
    if writable and not cnp.PyArray_ISWRITEABLE(arr):
        raise ValueError(f"{name} must be writable")
    cdef cnp.npy_intp *dims = cnp.PyArray_DIMS(arr)
    cdef int k
    for k in range(ndim):
        if dims[k] == 0:
            raise ValueError(f"{name} must not be empty, got shape {a.shape}")
        if dims[k] > INT_MAX:
            raise ValueError(f"{name} is too large, shape {a.shape}")
    return arr


cdef inline int _shape(str name, cnp.ndarray a, Py_ssize_t d0, Py_ssize_t d1=-1) except -1:
    """Check a's shape is (d0,) or (d0, d1)."""
    cdef cnp.npy_intp *dims = cnp.PyArray_DIMS(a)
    if dims[0] != d0 or (d1 >= 0 and dims[1] != d1):
        want = (d0,) if d1 < 0 else (<object>(d0, d1))
        raise ValueError(f"{name} must have shape {want}, got {(<object>a).shape}")
    return 0


cdef cnp.ndarray _out(str name, object a, int dtype, Py_ssize_t d0, Py_ssize_t d1=-1):
    """A writable C-contiguous output of `dtype` and shape (d0,) or (d0, d1):
    `a`, checked, or a new array when a is None."""
    cdef int ndim = 1 if d1 < 0 else 2
    cdef cnp.npy_intp dims[2]
    if a is None:
        dims[0] = d0
        dims[1] = d1
        return cnp.PyArray_EMPTY(ndim, dims, dtype, 0)
    cdef cnp.ndarray arr = _check(name, a, dtype, ndim, True)
    _shape(name, arr, d0, d1)
    return arr


cdef const int64_t *_rows(object rows, int *count) except? NULL:
    """Data of the row indices `rows` (non-empty 1-D C-contiguous int64; the C
    kernel checks their range) with their number in count, or NULL for None.
    The caller's argument keeps the array alive during the call."""
    if rows is None:
        return NULL
    cdef cnp.ndarray r = _check("rows", rows, cnp.NPY_INT64, 1)
    count[0] = r.shape[0]
    return <const int64_t *>cnp.PyArray_DATA(r)


# ---- the collection step, shared by kernels.StepSampler and _q15.Q15StepSampler ----
from libc.string cimport memcpy as _memcpy


cdef int _step_obs(cnp.ndarray raw, Py_ssize_t r, int K, int n, object obs) except -1:
    """obs (K x n values) into rows r .. r + K - 1 of raw (float64, C order): one memcpy
    for a C-contiguous float64 ndarray of that size, else NumPy's conversion (np.copyto)."""
    if (cnp.PyArray_CheckExact(obs) and cnp.PyArray_TYPE(<cnp.ndarray>obs) == cnp.NPY_FLOAT64
            and cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray>obs)
            and cnp.PyArray_SIZE(<cnp.ndarray>obs) == K * n):
        _memcpy(<double *>cnp.PyArray_DATA(raw) + r * n, cnp.PyArray_DATA(<cnp.ndarray>obs),
                K * n * sizeof(double))
    else:
        np.copyto(raw[r:r + K], np.reshape(obs, (K, n)))
    return 0


cdef class _StepRows:
    """The rollout buffer's rows as a collection step writes them, checked once: the
    base of kernels.StepSampler and _q15.Q15StepSampler, which set n, D, m from their
    model and then call _bind_rows. Step t writes rows r = t*stride + offset ... + K - 1."""
    cdef cnp.ndarray raw, so, co, sno, muo, vo, acts, noise, low, high, clipped
    cdef int K, n, D, m, N, stride, offset

    cdef int _bind_rows(self, raw_obs, s, cos, sin, mu, values, actions, noise, low, high,
                        clipped, int stride, int offset) except -1:
        cdef int n = self.n, D = self.D, m = self.m
        self.raw = _check("raw_obs", raw_obs, cnp.NPY_FLOAT64, 2, True)
        self.N = self.raw.shape[0]
        cdef int N = self.N
        _shape("raw_obs", self.raw, N, n)
        self.so = _out("s", s, cnp.NPY_FLOAT32, N, n)
        self.co = _out("cos", cos, cnp.NPY_FLOAT32, N, D)
        self.sno = _out("sin", sin, cnp.NPY_FLOAT32, N, D)
        self.muo = _out("mu", mu, cnp.NPY_FLOAT32, N, m)
        self.vo = _out("values", values, cnp.NPY_FLOAT32, N)
        self.acts = _out("actions", actions, cnp.NPY_FLOAT32, N, m)
        self.noise = _check("noise", noise, cnp.NPY_FLOAT32, 2)
        _shape("noise", self.noise, N, m)
        self.clipped = _check("clipped", clipped, cnp.NPY_FLOAT32, 2, True)
        self.K = self.clipped.shape[0]
        _shape("clipped", self.clipped, self.K, m)
        self.low = _check("low", low, cnp.NPY_FLOAT32, 1)
        self.high = _check("high", high, cnp.NPY_FLOAT32, 1)
        _shape("low", self.low, m)
        _shape("high", self.high, m)
        if stride < self.K or offset < 0 or offset + self.K > stride:
            raise ValueError(f"stride={stride}, offset={offset}: rows t*stride + offset .. "
                             f"+ {self.K} - 1 must not overlap from one step to the next")
        self.stride, self.offset = stride, offset
        return 0

    cdef Py_ssize_t _step_rows(self, Py_ssize_t t, object obs) except -1:
        """Step t's first row r, with obs copied into raw_obs[r .. r + K - 1]."""
        cdef Py_ssize_t r = t * self.stride + self.offset
        if t < 0 or r + self.K > self.N:
            raise ValueError(f"step {t} is outside the buffer")
        _step_obs(self.raw, r, self.K, self.n, obs)
        return r


cdef inline void _noise_and_clip(float *a, float *clipped, const float *mu, const float *z,
                                 const float *lo, const float *hi, int K, int m) noexcept nogil:
    """a = mu + z (float32, K x m) and clipped = np.minimum(np.maximum(a, lo), hi), NaN
    propagating as NumPy's do."""
    cdef Py_ssize_t i
    cdef float x
    for i in range(K * m):
        x = mu[i] + z[i]
        a[i] = x
        x = x if (x >= lo[i % m] or x != x) else lo[i % m]
        clipped[i] = x if (x <= hi[i % m] or x != x) else hi[i % m]
