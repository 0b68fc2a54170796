"""One update from a collected batch: returns and advantages, then the actor and
the critic, then the observation statistics (docs/algorithm.md):

- the rewards trained on: raw, or scaled by the running std of the discounted
  return (``reward_scale``, hdpg/rewardscale.py);
- the advantages: GAE(λ), normalised per batch; the critic's targets: the
  λ-return, or the paper's Monte Carlo R_t (``critic_target``; hdpg/rollout.py);
- the actor: epochs of minibatch Adam (or SGD) on the clipped loss, the rate
  annealed linearly over the run (``lr_anneal``; hdpg/actor.py);
- the critic: ``critic_epochs`` shuffled passes of paper eq. 6 (hdpg/critic.py,
  or the int16 critic of hdpg/q15/backend.py).

The actor and critic updates are independent given the advantages (both read
the batch, neither reads the other's model), so with ``parallel_update`` the
critic runs in a second thread while the actor runs in this one (the kernels
release the GIL). The critic's visiting order is drawn before either starts,
so the random stream, and the result, are the same as running them one after
the other.
"""
import threading
import time

import numpy as np

from . import kernels
from .critic import Critic
from .rollout import compute_returns


def targets_and_advantages(buf, cfg, rewards=None):
    """(critic targets, advantages, explained variance) of a batch, float64, per sample.

    Advantages are GAE(λ); the targets are the λ-return, or with
    ``critic_target='mc'`` the paper's Monte Carlo R_t (λ = 1). ``rewards`` (T x K)
    replaces the buffer's raw rewards (reward scaling). The explained variance is
    that of the targets by the values the batch was collected with: those of the
    critic as the previous update left it, on samples it was not fitted to (see
    docs/algorithm.md, "Explained variance").
    """
    T, K = buf.T, buf.K
    rewards = buf.rewards if rewards is None else rewards
    args = (rewards, buf.values.reshape(T, K), buf.terminated, buf.truncated,
            buf.trunc_values, buf.last_values, cfg.gamma)
    returns, adv = compute_returns(*args, cfg.gae_lambda)
    if cfg.critic_target == "mc" and cfg.gae_lambda != 1.0:
        returns, _ = compute_returns(*args, 1.0)
    returns, adv = returns.reshape(-1), adv.reshape(-1)
    explained = explained_variance(returns, buf.values)
    if cfg.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    return returns, adv, explained


def update(buf, actor, critic, normalizer, cfg, rng, reward_scaler, progress=0.0):
    """Update ``actor`` and ``critic`` from ``buf``, then merge the batch's remaining
    observations into ``normalizer``. ``reward_scaler`` (hdpg.rewardscale.RewardScaler)
    scales the rewards with ``reward_scale='return_std'``; ``progress`` is the fraction
    of the run's steps done before this batch (``lr_anneal``). Returns the update's
    diagnostics (a dict)."""
    t0 = time.perf_counter()
    rewards = None
    if cfg.reward_scale == "return_std":
        rewards = reward_scaler.scale(buf.rewards, buf.terminated | buf.truncated, cfg.gamma,
                                      cfg.reward_clip)
    returns, adv, explained = targets_and_advantages(buf, cfg, rewards)
    plan = Critic.plan(buf.N, cfg.critic_epochs, rng if cfg.critic_shuffle else None)
    critic_job = Job(critic.update, buf.cos, buf.sin, returns.astype(np.float32),
                     cfg.critic_beta, plan)
    t1 = time.perf_counter()
    if cfg.parallel_update:
        critic_job.start()
    lr_factor = 1.0 - progress if cfg.lr_anneal else 1.0
    stats = actor.update(buf.cos, buf.actions, buf.logp, adv.astype(np.float32), rng,
                         lr_factor=lr_factor)
    t2 = time.perf_counter()
    critic_job.join() if cfg.parallel_update else critic_job.run()
    t3 = time.perf_counter()
    normalizer.update(buf.raw_obs[buf.merged_rows:])
    stats.update(explained_variance=explained,
                 explained_variance_fit=explained_variance(
                     returns, kernels.critic_value(buf.cos, buf.sin, critic.M_re, critic.M_im)),
                 returns_s=t1 - t0, actor_s=t2 - t1, critic_s=critic_job.seconds,
                 critic_wait_s=t3 - t2, update_s=time.perf_counter() - t0)
    if rewards is not None:
        stats["reward_std"] = reward_scaler.std
    return stats


def explained_variance(targets, values):
    """1 - Var(targets - values)/Var(targets) (NaN when the targets are constant)."""
    values = np.asarray(values, np.float64)
    var_r = targets.var()
    return float(1.0 - (targets - values).var() / var_r) if var_r > 0 else float("nan")


class Job:
    """A function run in a thread (start/join) or inline (run), re-raising its error."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args
        self.error = None
        self.seconds = 0.0
        self.thread = None

    def run(self):
        t = time.perf_counter()
        try:
            self.fn(*self.args)
        except BaseException as e:  # re-raised in the caller's thread
            self.error = e
        self.seconds = time.perf_counter() - t
        if self.thread is None and self.error is not None:
            raise self.error

    def start(self):
        self.thread = threading.Thread(target=self.run, name="hdpg-critic", daemon=True)
        self.thread.start()

    def join(self):
        self.thread.join()
        if self.error is not None:
            raise self.error
