"""The rollout buffer (allocated once, written in place); its returns and advantages are the
learner's (csrc/returns.c, hdpg_gae).

Layout: T time steps of K environments; per-sample arrays have one row per
sample, row ``t*K + k``, so that step t of all K envs is the contiguous slice
``[t*K:(t+1)*K]`` the batched act kernel writes. Per-step scalars (rewards,
episode ends) are (T, K).
"""
import numpy as np


class RolloutBuffer:
    """Everything one batch needs; see the module docstring."""

    def __init__(self, T, K, n, m, D, alloc=np.zeros):
        """``alloc(shape, dtype)`` makes each array (hdpg.workers.shared_zeros for
        buffers that worker processes write)."""
        self.T, self.K, self.n, self.m, self.D = int(T), int(K), int(n), int(m), int(D)
        N = self.T * self.K
        self.N = N
        T, K = self.T, self.K
        self.raw_obs = alloc((N, n), np.float64)   # as the env gave them (normaliser update)
        self.s = alloc((N, n), np.float32)         # normalised
        self.cos = alloc((N, D), np.float32)       # X = cos P (actor) and Re Z (critic)
        self.sin = alloc((N, D), np.float32)       # Im Z
        self.mu = alloc((N, m), np.float32)
        self.values = alloc(N, np.float32)          # V(S_t) before this batch's update
        self.actions = alloc((N, m), np.float32)    # unclipped samples
        self.noise = alloc((N, m), np.float32)      # σ·ε, drawn at batch start
        self.logp = alloc(N, np.float32)            # log p(a_t) under the collecting policy
        self.rewards = alloc((T, K), np.float64)
        self.terminated = alloc((T, K), bool)
        self.truncated = alloc((T, K), bool)
        self.trunc_values = alloc((T, K), np.float64)  # V(final obs) where truncated
        self.last_values = alloc(K, np.float64)        # V(obs after the last step)
        self.merged_rows = 0  # rows already merged into the normaliser (obs_norm_every)

    def reset(self):
        self.merged_rows = 0  # rows already merged into the normaliser (obs_norm_every)
        self.terminated[:] = False
        self.truncated[:] = False
        self.trunc_values[:] = 0.0
        self.rewards[:] = 0.0

    def truncate(self, T):
        """A view of the first T steps (a short last batch), sharing memory."""
        if T == self.T:
            return self
        view = object.__new__(RolloutBuffer)
        view.__dict__.update(self.__dict__)
        N = T * self.K
        view.T, view.N = T, N
        for name in ("raw_obs", "s", "cos", "sin", "mu", "values", "actions", "noise", "logp"):
            setattr(view, name, getattr(self, name)[:N])
        for name in ("rewards", "terminated", "truncated", "trunc_values"):
            setattr(view, name, getattr(self, name)[:T])
        return view
