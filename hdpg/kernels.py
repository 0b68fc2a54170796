"""The float32 kernels of hdpg, as called by the trainer and by users.

Thin re-export of the compiled extension ``hdpg._kernels`` (C in csrc/,
Cython in hdpg/_kernels.pyx). Every function takes float32 C-contiguous
NumPy arrays (the actor model C may also be Fortran-ordered, which avoids a
copy), checks every shape and dtype, and raises ValueError/TypeError on a
wrong input. See csrc/hdpg.h for the math of each kernel.
"""
from hdpg._kernels import (  # noqa: F401
    act,
    actor_grad,
    actor_mean,
    critic_update,
    critic_value,
    encode,
    get_num_threads,
    has_openmp,
    project,
    set_num_threads,
    sincos,
)

__all__ = [
    "project", "encode", "sincos", "actor_mean", "critic_value", "critic_update",
    "actor_grad", "act", "has_openmp", "get_num_threads", "set_num_threads",
]
