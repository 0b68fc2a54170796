"""Reward scaling by the running std of the discounted return (``reward_scale='return_std'``).

Stable-Baselines3's ``VecNormalize(norm_reward=True)``: each env keeps a running
discounted return ``ret = ret·γ + r`` (set to 0 after the step that ends an
episode, terminated or truncated), the variance of those returns is tracked
over the whole run, and the update trains on ``clip(r / sqrt(var + eps),
±reward_clip)``. The mean of the returns is tracked but not subtracted (SB3
does the same: a shifted reward would change what termination is worth).

Differences from SB3, both deliberate:

- Statistics are merged once per batch, with the batch's T·K returns, by the
  parallel (Chan) form of Welford's update (``hdpg_stats_merge``, in the learner),
  **before** the batch is scaled: the batch is divided by a std that includes its
  own returns. SB3 merges every step, also before scaling that step's reward, so
  the two agree up to the granularity of the merge.
- The rewards in the rollout buffer stay raw (the collectors write them and the
  episode returns, hence ``mean_return_100``, are summed from them); the update
  scales a copy for its returns and advantages.

The scaling itself runs in the learner (csrc/learn.c, ``hdpg_learn_prepare``),
which updates this class's arrays in place.

The per-env returns, and the mean, variance and count of the statistics, are
model state (rows of hdpg/modelio.py). When the envs are reset (a new run, a
resume, a new env) the per-env returns restart at 0, as the episodes do; the
statistics carry on.
"""
import numpy as np


class RewardScaler:
    """The running per-env discounted returns and their statistics; see the module docstring."""

    def __init__(self, eps=1e-8):
        self.returns = np.zeros(0, np.float64)  # one per env, sized by reset_returns
        # mean, var, count of the discounted returns seen so far (the learner's ret_stats)
        self.stats_array = np.array([0.0, 1.0, 0.0], np.float64)
        self.eps = float(eps)

    # ---- state (hdpg/modelio.py) -------------------------------------------------
    def stats(self):
        """(mean, var, count) of the discounted returns seen so far."""
        return tuple(float(x) for x in self.stats_array)

    def set_stats(self, mean, var, count):
        self.stats_array[:] = (mean, var, count)

    def set_returns(self, returns):
        self.returns = np.array(returns, np.float64).reshape(-1)

    def reset_returns(self, K):
        """The envs were reset: K running returns, all 0."""
        self.returns = np.zeros(int(K), np.float64)

    def returns_for(self, K):
        """The running returns of K envs (restarted at 0 for another env count than the
        saved one), the array the learner updates."""
        if self.returns.shape != (K,):
            self.reset_returns(K)
        return self.returns

