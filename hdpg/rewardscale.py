"""Reward scaling by the running std of the discounted return (``reward_scale='return_std'``).

Stable-Baselines3's ``VecNormalize(norm_reward=True)``: each env keeps a running
discounted return ``ret = ret·γ + r`` (set to 0 after the step that ends an
episode, terminated or truncated), the variance of those returns is tracked
over the whole run, and the update trains on ``clip(r / sqrt(var + eps),
±reward_clip)``. The mean of the returns is tracked but not subtracted (SB3
does the same: a shifted reward would change what termination is worth).

Differences from SB3, both deliberate:

- Statistics are merged once per batch, with the batch's T·K returns, by the
  parallel (Chan) form of Welford's update (:class:`hdpg.normalizer.RunningNormalizer`
  with one column), **before** the batch is scaled: the batch is divided by a std
  that includes its own returns. SB3 merges every step, also before scaling that
  step's reward, so the two agree up to the granularity of the merge.
- The rewards in the rollout buffer stay raw (the collectors write them and the
  episode returns, hence ``mean_return_100``, are summed from them); this class
  returns a scaled copy for the returns and advantages of the update.

The per-env returns, and the mean, variance and count of the statistics, are
model state (rows of hdpg/modelio.py). When the envs are reset (a new run, a
resume, a new env) the per-env returns restart at 0, as the episodes do; the
statistics carry on.
"""
import numpy as np

from .normalizer import RunningNormalizer


class RewardScaler:
    """The running per-env discounted returns and their statistics; see the module docstring."""

    def __init__(self, eps=1e-8):
        self.returns = np.zeros(0, np.float64)  # one per env, sized by reset_returns/scale
        self._stats = RunningNormalizer(1, clip=np.inf, eps=eps)

    # ---- state (hdpg/modelio.py) -------------------------------------------------
    def stats(self):
        """(mean, var, count) of the discounted returns seen so far."""
        st = self._stats
        return float(st.mean[0]), float(st.var[0]), float(st.count)

    def set_stats(self, mean, var, count):
        self._stats.set_state([mean], [var], count)

    def set_returns(self, returns):
        self.returns = np.array(returns, np.float64).reshape(-1)

    def reset_returns(self, K):
        """The envs were reset: K running returns, all 0."""
        self.returns = np.zeros(int(K), np.float64)

    @property
    def std(self):
        return float(np.sqrt(self._stats.var[0] + self._stats.eps))

    # ---- one batch ---------------------------------------------------------------
    def discounted_returns(self, rewards, ends, gamma):
        """The running return after each step (T x K), continuing ``self.returns`` and
        leaving it at the batch's end (0 where the last step ended an episode)."""
        rewards = np.asarray(rewards, np.float64)
        T, K = rewards.shape
        if self.returns.shape != (K,):  # another env count than the saved one
            self.reset_returns(K)
        out = np.empty((T, K), np.float64)
        g = float(gamma)
        for k in range(K):  # Python floats: faster than T NumPy calls for small K
            acc = float(self.returns[k])
            col = [0.0] * T
            for t, (r, end) in enumerate(zip(rewards[:, k].tolist(), ends[:, k].tolist())):
                acc = acc * g + r
                col[t] = acc
                if end:
                    acc = 0.0
            out[:, k] = col
            self.returns[k] = acc
        return out

    def scale(self, rewards, ends, gamma, clip):
        """Merge this batch's running returns into the statistics, then return the
        batch's rewards (T x K) divided by the std of the returns and clipped to ±clip
        (a copy). γ and the clip are the config's, passed at each call."""
        self._stats.update(self.discounted_returns(rewards, ends, gamma).reshape(-1, 1))
        scaled = np.asarray(rewards, np.float64) / self.std
        return np.clip(scaled, -clip, clip)
