# Type stub of the compiled extension hdpg._q15 (hdpg/_q15.pyx and the
# hdpg/_checks.pxi it includes): the int16 fixed-point kernels (csrc/hdpg_q15.h).
# Every array must have the exact dtype of its format (never converted).

from typing import Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import TypeAlias

from hdpg._kernels import KernelError as KernelError

__all__ = ["cos_table", "simd_level", "SIMD_NONE", "SIMD_AVX2", "gen_projection",
           "quantize_obs", "project",
           "sincos", "encode", "actor_mean", "critic_value", "critic_update", "Q15Model",
           "Q15StepSampler",
           "act_work_bytes"]

# a C double argument: a Python float (or int) or a NumPy floating scalar (e.g. np.float32)
_Float: TypeAlias = Union[float, np.floating[Any]]

# hdpg_status code -> its C name (hdpg/_checks.pxi)
STATUS_NAMES: dict[int, str]

SIMD_NONE: int  # portable C
SIMD_AVX2: int  # x86-64 AVX2

def simd_level() -> int: ...
# the C cosine table (513 entries)
def cos_table() -> NDArray[np.int16]: ...
# (H_q (n, D), B_q (D,)) of the generator's stream for a 32-bit seed
def gen_projection(
    seed: int, mult: int, n: int, D: int
) -> tuple[NDArray[np.int16], NDArray[np.uint16]]: ...
def act_work_bytes(n: int, m: int) -> int: ...

# obs (N, n) -> s_q (N, n) in Q(s_frac)
def quantize_obs(
    obs: NDArray[np.float64],
    obs_mean: NDArray[np.float64],
    obs_inv_std: NDArray[np.float64],
    obs_clip: _Float,
    s_frac: int,
    out: Optional[NDArray[np.int16]] = None,
) -> NDArray[np.int16]: ...

# theta (N, D) = phase of S_q (N, n) through H_q (n, D) and B_q (D,)
def project(
    S_q: NDArray[np.int16],
    H_q: NDArray[np.int16],
    B_q: NDArray[np.uint16],
    phase_shift: int,
    out: Optional[NDArray[np.uint32]] = None,
    portable: bool = False,
) -> NDArray[np.uint32]: ...

# (cos_q, sin_q) Q15 of a phase array of any shape
def sincos(
    theta: NDArray[np.uint32], portable: bool = False
) -> tuple[NDArray[np.int16], NDArray[np.int16]]: ...

# (cos_q, sin_q), each (N, D) Q15: project and sincos, fused
def encode(
    S_q: NDArray[np.int16],
    H_q: NDArray[np.int16],
    B_q: NDArray[np.uint16],
    phase_shift: int,
    cos_out: Optional[NDArray[np.int16]] = None,
    sin_out: Optional[NDArray[np.int16]] = None,
    portable: bool = False,
) -> tuple[NDArray[np.int16], NDArray[np.int16]]: ...

# mu_q (N, m) Q15.16 from X_q (N, D), Ct_q (m, D) and the column exponents c_frac (m,)
def actor_mean(
    X_q: NDArray[np.int16],
    Ct_q: NDArray[np.int16],
    c_frac: NDArray[np.int8],
    out: Optional[NDArray[np.int32]] = None,
    portable: bool = False,
) -> NDArray[np.int32]: ...

# V_q (N,) Q15.16 from cos_q, sin_q (N, D) and M_re_q, M_im_q (D,) in Q(m_frac)
def critic_value(
    cos_q: NDArray[np.int16],
    sin_q: NDArray[np.int16],
    M_re_q: NDArray[np.int16],
    M_im_q: NDArray[np.int16],
    m_frac: int,
    out: Optional[NDArray[np.int32]] = None,
    portable: bool = False,
) -> NDArray[np.int32]: ...

# paper eq. 6 in fixed point, in place on W_re, W_im (D,); rows: the visiting order
def critic_update(
    cos_q: NDArray[np.int16],
    sin_q: NDArray[np.int16],
    W_re: NDArray[np.int32],
    W_im: NDArray[np.int32],
    R_q: NDArray[np.int32],
    step_q: int,
    w_frac: int,
    rows: Optional[NDArray[np.int64]] = None,
    portable: bool = False,
) -> None: ...

# an int16 policy for the C act path (hdpg_q15_model); keeps references to the arrays
class Q15Model:
    # H_q = B_q = None with gen_seed, gen_mult: a generated projection;
    # M_re_q = M_im_q = None: no critic
    def __init__(
        self,
        *,
        obs_mean: NDArray[np.float64],
        obs_inv_std: NDArray[np.float64],
        obs_clip: _Float,
        s_frac: int,
        H_q: Optional[NDArray[np.int16]],
        B_q: Optional[NDArray[np.uint16]],
        h_frac: int,
        Ct_q: NDArray[np.int16],
        c_frac: NDArray[np.int8],
        M_re_q: Optional[NDArray[np.int16]] = None,
        M_im_q: Optional[NDArray[np.int16]] = None,
        m_frac: Optional[int] = None,
        gen_seed: Optional[int] = None,
        gen_mult: Optional[int] = None,
    ) -> None: ...
    @property
    def n(self) -> int: ...
    @property
    def D(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def has_critic(self) -> bool: ...
    @property
    def phase_shift(self) -> int: ...
    # obs (K, n) -> (mu_q (K, m), V_q (K,) or None without critic), Q15.16
    def act(
        self,
        obs: NDArray[np.float64],
        mu_out: Optional[NDArray[np.int32]] = None,
        V_out: Optional[NDArray[np.int32]] = None,
        s_out: Optional[NDArray[np.int16]] = None,
        portable: bool = False,
    ) -> tuple[NDArray[np.int32], Optional[NDArray[np.int32]]]: ...
    # one quantised observation s_q (n,) -> (mu_q (m,), V_q or None without critic)
    def forward(
        self, s_q: NDArray[np.int16], portable: bool = False
    ) -> tuple[NDArray[np.int32], Optional[int]]: ...

# the base of Q15StepSampler (hdpg/_checks.pxi): no Python-visible members
class _StepRows: ...

# the int16 collection step of one Q15Model (with its critic) over one rollout buffer
class Q15StepSampler(_StepRows):
    def __init__(
        self,
        model: Q15Model,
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
