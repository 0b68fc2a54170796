"""One update from a collected batch: returns and advantages, then the actor and
the critic, then the observation statistics. The one place where a new critic
solver or policy step goes, and where the options choose among them
(docs/algorithm.md):

- the rewards trained on: raw, or scaled by the running std of the discounted
  return (``reward_scale``, hdpg/rewardscale.py);
- the critic: passes of paper eq. 6, or the batch's ridge problem solved exactly
  (``critic_solver``, hdpg/critic.py);
- the actor: epochs of minibatch Adam/SGD on the clipped loss (hdpg/actor.py), or
  one natural-gradient step of a fixed KL (``policy_step``, hdpg/natural.py); the
  Adam/SGD rate optionally adapted to the update's KL (``lr_adapt_kl``) and
  annealed linearly over the run (``lr_anneal``).

The actor and critic updates are independent given the advantages (both read
the batch, neither reads the other's model), so with ``parallel_update`` the
critic runs in a second thread while the actor runs in this one (not with
``overlap_update``, whose collection holds the second core) (the kernels,
and the dense solves of hdpg/linalg.py, release the GIL). The critic's visiting order is drawn before either starts,
so the random stream, and the result, are the same as running them one after
the other.
"""
import threading
import time

import numpy as np

from . import kernels
from .critic import Critic
from .natural import mean_kl, natural_step
from .rollout import compute_returns

# lr_adapt_kl: the factor of each change of the rate's multiplier, and its range.
LR_ADAPT_FACTOR = 1.5
LR_SCALE_RANGE = (0.01, 100.0)


def targets_and_advantages(buf, cfg, rewards=None):
    """(critic targets, advantages, explained variance) of a batch, float64, per sample.

    Advantages are GAE(λ); the targets are the λ-return, or with
    ``critic_target='mc'`` SPEC's Monte Carlo R_t (λ = 1). ``rewards`` (T x K)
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


def update(buf, actor, critic, normalizer, cfg, rng, reward_scaler=None, progress=0.0):
    """Update ``actor`` and ``critic`` from ``buf``, then merge the batch's remaining
    observations into ``normalizer``. ``reward_scaler`` (hdpg.rewardscale.RewardScaler)
    is used with ``reward_scale='return_std'``; ``progress`` is the fraction of the
    run's steps done before this batch (``lr_anneal``). Returns the update's
    diagnostics (a dict)."""
    t0 = time.perf_counter()
    rewards = None
    if cfg.reward_scale == "return_std":
        rewards = reward_scaler.scale(buf.rewards, buf.terminated | buf.truncated, cfg.gamma,
                                      cfg.reward_clip)
    returns, adv, explained = targets_and_advantages(buf, cfg, rewards)
    critic_job = critic_step(critic, buf, returns, cfg, rng)  # draws eq. 6's order now
    t1 = time.perf_counter()
    # With overlap_update the collection already holds the second core.
    threaded = cfg.parallel_update and not cfg.overlap_update
    if threaded:
        critic_job.start()
    stats = policy_step(actor, buf, adv.astype(np.float32), cfg, rng, progress)
    t2 = time.perf_counter()
    critic_job.join() if threaded else critic_job.run()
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


def critic_step(critic, buf, returns, cfg, rng):
    """The critic's update as a :class:`Job`: ``critic_epochs`` passes of paper eq. 6 (the
    visiting order drawn from ``rng`` now), or the exact ridge fit (``critic_solver``)."""
    if cfg.critic_solver == "lstsq":
        return Job(critic.fit, buf.cos, buf.sin, returns, cfg.critic_ridge)
    plan = Critic.plan(buf.N, cfg.critic_epochs, rng if cfg.critic_shuffle else None,
                       cfg.critic_shuffle_block)
    return Job(critic.update, buf.cos, buf.sin, returns.astype(np.float32),
               cfg.critic_beta, plan)


def proximal(actor, buf, adv):
    """overlap_update's batch was collected by the policy one update behind the one
    being updated. As decoupled PPO (Hilton et al. 2021, "Batch size-invariance for
    policy optimization"): the clip is centred on the proximal policy (the current
    one, π_prox), and each sample's advantage is weighted by π_prox / π_behaviour,
    the importance weight from the collecting policy. Both factors are positive and
    the clipped objective is linear in A, so this is the kernels' objective with
    logp_old = log π_prox and A·w. Returns (logp_prox, weighted adv) as float32 and
    the weights' mean and max."""
    logp_prox = actor.log_prob(buf.cos, buf.actions)
    w = np.exp(logp_prox - buf.logp.astype(np.float64))
    return (logp_prox.astype(np.float32), (adv * w).astype(np.float32),
            dict(behaviour_weight_mean=float(w.mean()), behaviour_weight_max=float(w.max())))


def policy_step(actor, buf, adv, cfg, rng, progress):
    """The actor's update (``policy_step``), with the rate's annealing and adaptation."""
    anneal = 1.0 - progress if cfg.lr_anneal else 1.0
    logp_old, extra = buf.logp, {}
    if cfg.overlap_update:
        logp_old, adv, extra = proximal(actor, buf, adv)
    if cfg.policy_step == "natural":
        stats = natural_step(actor, buf.cos, buf.actions, logp_old, adv,
                             cfg.target_kl_step * anneal, cfg.natural_damping)
        stats.update(extra)
        return stats
    adapt = cfg.lr_adapt_kl > 0
    if adapt:
        C_old, log_sigma_old = actor.C.copy(), actor.log_sigma.copy()
    stats = actor.update(buf.cos, buf.actions, logp_old, adv, rng,
                         lr_factor=anneal * (actor.lr_scale if adapt else 1.0))
    stats.update(extra)
    if adapt:
        stats["kl"] = mean_kl(buf.cos, C_old, actor.C, log_sigma_old, actor.log_sigma)
        actor.lr_scale = adapt_lr_scale(actor.lr_scale, stats["kl"], cfg.lr_adapt_kl)
        stats["lr_scale"] = actor.lr_scale
    return stats


def adapt_lr_scale(scale, kl, target):
    """The rate's multiplier after an update of mean KL ``kl``: ÷1.5 above 1.5·target,
    ×1.5 below target/1.5, unchanged between; kept in LR_SCALE_RANGE."""
    if kl > LR_ADAPT_FACTOR * target:
        scale /= LR_ADAPT_FACTOR
    elif kl < target / LR_ADAPT_FACTOR:
        scale *= LR_ADAPT_FACTOR
    lo, hi = LR_SCALE_RANGE
    return float(min(max(scale, lo), hi))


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
