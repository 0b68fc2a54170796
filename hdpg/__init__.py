"""hdpg: hyperdimensional policy-based reinforcement learning (HDPG).

Data flows observation -> normaliser -> projection -> actor / critic ->
rollout buffer -> update; each stage has its own module.

    >>> from hdpg import HDPG
    >>> model = HDPG("InvertedPendulum-v4", dim=256, seed=0).learn(60_000)
"""
__version__ = "0.1.0"

import os

# OpenMP threads that wait for work sleep instead of spinning, unless the user says
# otherwise. libgomp reads this when the C extensions load it, so it is set before
# any of them is imported. With --threads 2 and a busy loop on the other core,
# Walker2d trained at 0.51x the bare env with spinning threads, 0.71x with sleeping
# ones, and 0.73x with one thread (docs/algorithm.md, "Kernel threads").
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .config import HDPGConfig  # noqa: E402


def __getattr__(name):
    # The agent pulls in the C kernels; import it on first use so that
    # ``import hdpg`` (and the CLI's --help) stays light.
    if name == "HDPG":
        from .agent import HDPG
        return HDPG
    raise AttributeError(f"module 'hdpg' has no attribute {name!r}")


__all__ = ["HDPG", "HDPGConfig", "__version__"]
