"""Running observation statistics: mean and variance, merged batch by batch.

The statistics are float64 and merged with the parallel form of Welford's
algorithm (Chan et al.), so merging a batch gives the same mean and variance as
one pass over all samples; the merge is the learner's (``hdpg_stats_merge``,
csrc/returns.c), which also runs it after each update, on these same arrays. They
are frozen while a batch is collected and while the model is updated
(docs/algorithm.md), so the act kernel reads a fixed ``mean`` and ``inv_std``
(float32 copies kept in step with the float64 state).
"""
import numpy as np

from . import _learn


class RunningNormalizer:
    """Mean/variance of the observations seen so far; see the module docstring."""

    def __init__(self, n, clip=10.0, eps=1e-8, enabled=True):
        self.n = int(n)
        self.clip = float(clip)
        self.eps = float(eps)
        self.enabled = bool(enabled)
        # Written in place (by the learner too): mean, var (n) and count (1,).
        self.mean = np.zeros(self.n, np.float64)
        self.var = np.ones(self.n, np.float64)
        self.count_array = np.zeros(1, np.float64)
        # What the kernels read (float32, C-contiguous).
        self.mean32 = np.zeros(self.n, np.float32)
        self.inv_std32 = np.ones(self.n, np.float32)

    @property
    def count(self):
        return float(self.count_array[0])

    def update(self, batch):
        """Merge a batch (N x n) of raw observations into the statistics."""
        if not self.enabled:
            return
        batch = np.ascontiguousarray(batch, np.float64).reshape(-1, self.n)
        _learn.stats_merge(self.mean, self.var, self.count_array, self.mean32,
                           self.inv_std32, batch, self.eps)

    def _refresh(self):
        self.mean32[:] = self.mean
        self.inv_std32[:] = 1.0 / np.sqrt(self.var + self.eps)

    def state(self):
        return {"obs_mean": self.mean.copy(), "obs_var": self.var.copy(),
                "obs_count": np.array(self.count, np.float64)}

    def set_state(self, mean, var, count):
        self.mean[:] = np.asarray(mean, np.float64).reshape(self.n)
        self.var[:] = np.asarray(var, np.float64).reshape(self.n)
        self.count_array[0] = float(count)
        self._refresh()
