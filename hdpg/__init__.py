"""hdpg: hyperdimensional policy-based reinforcement learning (HDPG).

Data flows observation -> normaliser -> projection -> actor / critic ->
rollout buffer -> update; each stage has its own module.

    >>> from hdpg import HDPG
    >>> model = HDPG("InvertedPendulum-v4", dim=256, seed=0).learn(60_000)
"""
__version__ = "0.1.0"

from .config import HDPGConfig  # noqa: E402


def __getattr__(name):
    # The agent pulls in the C kernels; import it on first use so that
    # ``import hdpg`` (and the CLI's --help) stays light.
    if name == "HDPG":
        from .agent import HDPG
        return HDPG
    raise AttributeError(f"module 'hdpg' has no attribute {name!r}")


__all__ = ["HDPG", "HDPGConfig", "__version__"]
