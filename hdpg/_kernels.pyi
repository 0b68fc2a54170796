# Type stub of the compiled extension hdpg._kernels (hdpg/_kernels.pyx and the
# hdpg/_checks.pxi it includes): the float32 kernels. Arrays are checked at run time
# for dtype, ndim, shape and C layout (TypeError / ValueError); the C actor model C
# (D, m) may also be Fortran-ordered, which avoids a copy.

from typing import Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import TypeAlias

__all__ = [
    "project", "encode", "sincos", "actor_mean", "critic_value", "critic_update",
    "actor_grad", "act", "StepSampler", "has_openmp", "get_num_threads", "set_num_threads",
    "SIMD_PATHS", "simd_path", "simd_supported", "set_simd_path", "KernelError", "STATUS_OK",
    "STATUS_NULL", "STATUS_SIZE", "STATUS_VALUE",
    "STATUS_FORMAT", "STATUS_CHECKSUM", "STATUS_NONFINITE",
]

# a C double argument: a Python float (or int) or a NumPy floating scalar (e.g. np.float32)
_Float: TypeAlias = Union[float, np.floating[Any]]

# the hdpg_status codes of csrc/hdpg.h, as KernelError.status holds them
STATUS_OK: int
STATUS_NULL: int
STATUS_SIZE: int
STATUS_VALUE: int
STATUS_FORMAT: int
STATUS_CHECKSUM: int
STATUS_NONFINITE: int
# hdpg_status code -> its C name (hdpg/_checks.pxi)
STATUS_NAMES: dict[int, str]

class KernelError(ValueError):
    status: int
    status_name: str
    def __init__(self, status: int, message: str) -> None: ...
    def __reduce__(self) -> tuple[type[KernelError], tuple[int, str]]: ...

def has_openmp() -> bool: ...
def get_num_threads() -> int: ...
def set_num_threads(n: int) -> None: ...

# "default", "avx2", "avx512", by index of csrc/hdpg.h's SIMD paths
SIMD_PATHS: tuple[str, ...]

def simd_path() -> str: ...
def simd_supported() -> tuple[str, ...]: ...
def set_simd_path(name: str) -> None: ...

# P = S.H + B: S (N, n), H (n, D), B (D,) -> P (N, D)
def project(
    S: NDArray[np.float32],
    H: NDArray[np.float32],
    B: NDArray[np.float32],
    out: Optional[NDArray[np.float32]] = None,
) -> NDArray[np.float32]: ...

# (cos P, sin P), each (N, D)
def encode(
    S: NDArray[np.float32],
    H: NDArray[np.float32],
    B: NDArray[np.float32],
    cos_out: Optional[NDArray[np.float32]] = None,
    sin_out: Optional[NDArray[np.float32]] = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]: ...

# (cos x, sin x) of a 1-D array
def sincos(x: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]: ...

# mu = X.C: X (N, D), C (D, m) -> mu (N, m)
def actor_mean(
    X: NDArray[np.float32],
    C: NDArray[np.float32],
    out: Optional[NDArray[np.float32]] = None,
) -> NDArray[np.float32]: ...

# V = (cos P.M_re + sin P.M_im) / D -> V (N,)
def critic_value(
    cos_P: NDArray[np.float32],
    sin_P: NDArray[np.float32],
    M_re: NDArray[np.float32],
    M_im: NDArray[np.float32],
    out: Optional[NDArray[np.float32]] = None,
) -> NDArray[np.float32]: ...

# paper eq. 6, in place on M_re, M_im; rows: the visiting order (int64)
def critic_update(
    cos_P: NDArray[np.float32],
    sin_P: NDArray[np.float32],
    M_re: NDArray[np.float32],
    M_im: NDArray[np.float32],
    targets: NDArray[np.float32],
    beta: _Float,
    rows: Optional[NDArray[np.int64]] = None,
) -> None: ...

# (grad (D, m) in Fortran order, loss) of the clipped policy loss
def actor_grad(
    X: NDArray[np.float32],
    actions: NDArray[np.float32],
    logp_old: NDArray[np.float32],
    adv: NDArray[np.float32],
    C: NDArray[np.float32],
    sigma: NDArray[np.float32],
    clip_eps: _Float,
    grad_out: Optional[NDArray[np.float32]] = None,
    logp_out: Optional[NDArray[np.float32]] = None,
    grad_log_sigma_out: Optional[NDArray[np.float32]] = None,
    rows: Optional[NDArray[np.int64]] = None,
) -> tuple[NDArray[np.float32], float]: ...

# the fused per-step path: obs (K, n) float64 into the (K, ...) outputs, in place
def act(
    obs: NDArray[np.float64],
    obs_mean: NDArray[np.float32],
    obs_inv_std: NDArray[np.float32],
    obs_clip: _Float,
    H: NDArray[np.float32],
    B: NDArray[np.float32],
    C: NDArray[np.float32],
    M_re: NDArray[np.float32],
    M_im: NDArray[np.float32],
    s_out: Optional[NDArray[np.float32]],
    cos_out: Optional[NDArray[np.float32]],
    sin_out: Optional[NDArray[np.float32]],
    mu_out: Optional[NDArray[np.float32]],
    v_out: Optional[NDArray[np.float32]],
) -> None: ...

# the base of StepSampler (hdpg/_checks.pxi): no Python-visible members
class _StepRows: ...

# the collection step of one model over one rollout buffer; C must be Fortran-ordered
class StepSampler(_StepRows):
    def __init__(
        self,
        obs_mean: NDArray[np.float32],
        obs_inv_std: NDArray[np.float32],
        obs_clip: _Float,
        H: NDArray[np.float32],
        B: NDArray[np.float32],
        C: NDArray[np.float32],
        M_re: NDArray[np.float32],
        M_im: NDArray[np.float32],
        raw_obs: NDArray[np.float64],
        s: Optional[NDArray[np.float32]],
        cos: Optional[NDArray[np.float32]],
        sin: Optional[NDArray[np.float32]],
        mu: Optional[NDArray[np.float32]],
        values: Optional[NDArray[np.float32]],
        actions: Optional[NDArray[np.float32]],
        noise: NDArray[np.float32],
        low: NDArray[np.float32],
        high: NDArray[np.float32],
        clipped: NDArray[np.float32],
        stride: int = 1,
        offset: int = 0,
    ) -> None: ...
    # step t: obs (K, n) float64, or anything np.copyto takes as K x n values
    def __call__(self, t: int, obs: ArrayLike) -> None: ...
