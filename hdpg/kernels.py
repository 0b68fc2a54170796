"""The float32 kernels of hdpg, as called by the trainer and by users.

Thin re-export of the compiled extension ``hdpg._kernels`` (C in csrc/,
Cython in hdpg/_kernels.pyx). Every function takes float32 C-contiguous
NumPy arrays (the actor model C may also be Fortran-ordered, which avoids a
copy), checks every shape and dtype, and raises ValueError/TypeError on a
wrong input. See csrc/hdpg.h for the math of each kernel.

A status other than HDPG_OK from a C kernel -- float32 here, or int16 in
``hdpg._q15`` -- raises ``KernelError``, a ValueError with ``.status`` (one of
the ``STATUS_*`` codes of csrc/hdpg.h) and ``.status_name``; e.g. an
observation holding NaN or inf gives ``STATUS_NONFINITE``.

The kernels are compiled for several SIMD paths ("default", i.e. SSE2 on
x86-64 and the only path elsewhere; "avx2"; "avx512") that give the same bits.
They run the widest this CPU has; ``HDPG_SIMD=<path>`` in the environment (read
at import; a path this CPU cannot run is a RuntimeError) or ``set_simd_path``
chooses another, and ``simd_path()`` names the one that runs.
"""
import os

try:
    from hdpg._kernels import (  # noqa: F401
        STATUS_CHECKSUM,
        STATUS_FORMAT,
        STATUS_NONFINITE,
        STATUS_NULL,
        STATUS_OK,
        STATUS_SIZE,
        STATUS_VALUE,
        SIMD_PATHS,
        KernelError,
        StepSampler,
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
        set_simd_path,
        simd_path,
        simd_supported,
        sincos,
    )
except ModuleNotFoundError as e:
    if e.name != "hdpg._kernels":
        raise
    raise ModuleNotFoundError(
        f"hdpg's compiled kernels (hdpg._kernels) are not in {os.path.dirname(__file__)}: "
        f"Python is importing the source folder of a checkout, where they are not built. "
        f"Run from another folder, or install the checkout with `pip install -e .`, which "
        f"builds them in place.", name=e.name) from None

# One kernel thread unless OMP_NUM_THREADS asks for more. The per-step kernels are too
# small to split, and libgomp's waiting threads make two slower than one when another
# process holds a core: HDPG("HalfCheetah-v4").learn() ran at 6810-8105 steps/s with two
# threads against 11709-11884 with one, a busy loop on the other core.
# set_num_threads(k) still chooses k.
if "OMP_NUM_THREADS" not in os.environ:
    set_num_threads(1)

__all__ = [
    "project", "encode", "sincos", "actor_mean", "critic_value", "critic_update",
    "actor_grad", "act", "StepSampler", "has_openmp", "get_num_threads", "set_num_threads",
    "SIMD_PATHS", "simd_path", "simd_supported", "set_simd_path", "KernelError", "STATUS_OK",
    "STATUS_NULL", "STATUS_SIZE", "STATUS_VALUE",
    "STATUS_FORMAT", "STATUS_CHECKSUM", "STATUS_NONFINITE",
]
