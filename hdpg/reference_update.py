"""The NumPy reference of the C update (csrc/learn.c, csrc/returns.c, csrc/rng.c).

This is the update hdpg ran in NumPy before it moved to C (hdpg/update.py,
actor.py's Adam, rollout.compute_returns, normalizer.py, rewardscale.py at
4436704), kept as the reference the C is checked against, with two changes that
the C made on purpose:

- the random orders (the actor's minibatches, the critic's epochs) come from the
  learner's counter-based generator, implemented here independently in NumPy
  (:class:`Rng`), instead of NumPy's PCG64;
- sums over samples run left to right (``np.cumsum``), as the C's loops do, where
  NumPy's ``mean``/``std`` sum pairwise.

Its float64 exp and log are Python's ``math`` functions, i.e. the C library's, as
the C update calls them (NumPy has its own SIMD exp and log on some CPUs). With the
same operations in the same order, IEEE arithmetic and the same libm, the C and this
reference give the same bits, which is what test_learn.py asserts.

The kernels it calls (actor_grad, critic_update, critic_value and the int16
critic update) are the C kernels, each tested against its own float64 or golden
reference in test_kernels.py and test_q15_kernels.py: what is referenced here is
the update around them. State is a dict of arrays by the learner's names
(hdpg.update.learn_state), updated in place.
"""
import math
from types import SimpleNamespace

import numpy as np

from hdpg import _q15, kernels
from hdpg.q15.quantize import quantize_targets, step_q

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
W_FRAC = 20
EPS = 1e-8


# ---- the generator ---------------------------------------------------------------
def mix64(z):
    """splitmix64's finaliser on a uint64 array (NumPy wraps uint64 products)."""
    z = np.asarray(z, np.uint64)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


class Rng:
    """Word i (i = 1, 2, ...) of key k: mix64(k + i·GOLDEN mod 2^64); state (key, counter)."""

    def __init__(self, state):
        self.key, self.counter = int(state[0]), int(state[1])

    def words(self, count):
        i = np.arange(self.counter + 1, self.counter + 1 + count, dtype=np.uint64)
        self.counter += count
        with np.errstate(over="ignore"):
            return mix64(np.uint64(self.key) + i * np.uint64(GOLDEN))

    def permutation(self, N):
        """Fisher-Yates from the top: swap i with floor(hi32(word)·(i+1) / 2^32)."""
        perm = list(range(N))
        w = self.words(N - 1) if N > 1 else np.zeros(0, np.uint64)
        for step, i in enumerate(range(N - 1, 0, -1)):
            j = (int(w[step]) >> 32) * (i + 1) >> 32
            perm[i], perm[j] = perm[j], perm[i]
        return np.array(perm, np.int64)

    def state(self):
        return self.key, self.counter


def exp(x):
    """math.exp (libm) element by element."""
    return np.array([math.exp(v) for v in np.asarray(x, np.float64).reshape(-1)])


def seq_sum(x):
    """The left-to-right float64 sum of x (as a C loop adds)."""
    x = np.asarray(x, np.float64).reshape(-1)
    return float(np.cumsum(x)[-1]) if x.size else 0.0


# ---- returns and statistics -------------------------------------------------------
def gae(rewards, values, terminated, truncated, trunc_values, last_values, gamma, lam):
    """(R, Â), (T, K) float64: rollout.compute_returns as it was."""
    rewards = np.asarray(rewards, np.float64)
    T, K = rewards.shape
    values = np.asarray(values, np.float64).reshape(T, K)
    adv = np.zeros((T, K), np.float64)
    gl = gamma * lam
    for k in range(K):
        a_next, v_next = 0.0, float(last_values[k])
        for t in range(T - 1, -1, -1):
            r, v = float(rewards[t, k]), float(values[t, k])
            if terminated[t, k]:
                a_next = r - v
            elif truncated[t, k]:
                a_next = r + gamma * float(trunc_values[t, k]) - v
            else:
                a_next = r + gamma * v_next - v + gl * a_next
            adv[t, k] = a_next
            v_next = v
    return adv + values, adv


def stats_merge(mean, var, count, rows):
    """Chan's merge of rows (nb x n) into (mean, var, count); returns the new triple."""
    rows = np.asarray(rows, np.float64)
    nb = rows.shape[0]
    if nb == 0:
        return mean, var, count
    b_mean = np.cumsum(rows, axis=0)[-1] / nb
    b_var = np.cumsum((rows - b_mean) * (rows - b_mean), axis=0)[-1] / nb
    if count == 0:
        return b_mean, b_var, float(nb)
    tot = count + nb
    delta = b_mean - mean
    m2 = var * count + b_var * nb + delta * delta * count * nb / tot
    return mean + delta * nb / tot, m2 / tot, tot


def explained_variance(targets, values):
    t = np.asarray(targets, np.float64)
    d = t - np.asarray(values, np.float64)
    vt = seq_sum((t - seq_sum(t) / t.size) ** 2) / t.size
    vd = seq_sum((d - seq_sum(d) / d.size) ** 2) / d.size
    return 1.0 - vd / vt if vt > 0 else math.nan


# ---- the optimisers ---------------------------------------------------------------
def adam_step(param, m, v, grad, t, lr, cfg):
    """The bias-corrected Adam step on the loss gradient, in param's dtype, in place
    (hdpg/actor.py's Adam.step as it was)."""
    b1, b2 = cfg.adam_beta1, cfg.adam_beta2
    m *= b1
    m += (1.0 - b1) * grad
    v *= b2
    tmp = grad * grad
    tmp *= (1.0 - b2)
    v += tmp
    step = lr * math.sqrt(1.0 - b2 ** t) / (1.0 - b1 ** t)
    tmp = np.sqrt(v)
    tmp += cfg.adam_eps
    tmp = m / tmp
    tmp *= step
    param -= tmp.astype(param.dtype, copy=False)


# ---- the update ------------------------------------------------------------------
def begin_batch(state, cfg, steps):
    if cfg.sigma_mode != "schedule":
        return
    s = cfg.sigma_init
    if cfg.sigma_half_life > 0:
        s = max(cfg.sigma_min, cfg.sigma_init * 0.5 ** (steps / cfg.sigma_half_life))
    s = max(s, cfg.sigma_min)
    state["log_sigma"][:] = math.log(s)
    state["sigma"][:] = s


def update(state, buf, cfg, progress, int16=False):
    """One update of ``state`` (in place) from ``buf``; the diagnostics (a dict)."""
    T, K = buf.T, buf.K
    N = T * K
    rng = Rng(state["rng"])
    term, trunc = np.asarray(buf.terminated, bool), np.asarray(buf.truncated, bool)
    rewards = buf.rewards
    out = {}
    if cfg.reward_scale == "return_std":
        disc = np.empty((T, K))
        for k in range(K):
            acc = float(state["ret_running"][k])
            for t in range(T):
                acc = acc * cfg.gamma + float(buf.rewards[t, k])
                disc[t, k] = acc
                if term[t, k] or trunc[t, k]:
                    acc = 0.0
            state["ret_running"][k] = acc
        rs = state["ret_stats"]
        mean, var, count = stats_merge(rs[0:1], rs[1:2], rs[2], disc.reshape(-1, 1))
        rs[:] = (mean[0], var[0], count)
        std = math.sqrt(rs[1] + EPS)
        rewards = np.clip(buf.rewards / std, -cfg.reward_clip, cfg.reward_clip)
        out["reward_std"] = std
    values = buf.values.reshape(T, K)
    args = (rewards, values, term, trunc, buf.trunc_values, buf.last_values, cfg.gamma)
    ret, adv = gae(*args, cfg.gae_lambda)
    if cfg.critic_target == "mc" and cfg.gae_lambda != 1.0:
        ret, _ = gae(*args, 1.0)
    ret, adv = ret.reshape(-1), adv.reshape(-1)
    out["explained_variance"] = explained_variance(ret, buf.values)
    if cfg.norm_adv:
        mean = seq_sum(adv) / N
        std = math.sqrt(seq_sum((adv - mean) * (adv - mean)) / N)
        adv = (adv - mean) / (std + EPS)
    adv32, targets = adv.astype(np.float32), ret.astype(np.float32)
    plan = ([rng.permutation(N) for _ in range(cfg.critic_epochs)] if cfg.critic_shuffle
            else [None] * cfg.critic_epochs)
    out.update(actor(state, buf, adv32, cfg, rng, progress))
    critic(state, buf, targets, cfg, plan, int16)
    if cfg.normalize_obs:
        n = state["obs_mean"].shape[0]
        mean, var, count = stats_merge(state["obs_mean"], state["obs_var"],
                                       state["obs_count"][0],
                                       buf.raw_obs[buf.merged_rows:].reshape(-1, n))
        state["obs_mean"][:], state["obs_var"][:], state["obs_count"][0] = mean, var, count
        state["obs_mean32"][:] = state["obs_mean"]
        state["obs_inv_std32"][:] = 1.0 / np.sqrt(state["obs_var"] + EPS)
    M_re, M_im = critic_values(state, int16)
    V = kernels.critic_value(buf.cos, buf.sin, M_re, M_im)
    out["explained_variance_fit"] = explained_variance(ret, V)
    state["rng"][:] = np.array(rng.state(), np.uint64)
    return out


def actor(state, buf, adv32, cfg, rng, progress):
    """Epochs x minibatches of the clipped objective (hdpg/actor.py's Actor.update as it was)."""
    N = buf.T * buf.K
    C = state["Ct"].T  # the D x m model, Fortran order
    n_mb = max(1, int(round(N / cfg.minibatch_size)))
    sig_ratio = seq_sum(exp(state["log_sigma"])) / state["log_sigma"].size / cfg.sigma_init
    lr = cfg.lr * sig_ratio ** cfg.lr_sigma_power * (1.0 - progress if cfg.lr_anneal else 1.0)
    learned = cfg.sigma_mode == "learned"
    logp_new = np.empty(N, np.float32)
    grad = np.zeros_like(C)
    gls = np.zeros(C.shape[1], np.float32)
    loss, epochs_run, kls, clips = 0.0, 0, [], []
    for _ in range(cfg.epochs):
        kls, clips = [], []
        for idx in np.array_split(rng.permutation(N), n_mb):
            k = idx.shape[0]
            lp = logp_new[:k]
            _, loss = kernels.actor_grad(buf.cos, buf.actions, buf.logp, adv32, C,
                                         state["sigma"], cfg.clip_eps, grad_out=grad,
                                         logp_out=lp, grad_log_sigma_out=gls if learned else None,
                                         rows=idx)
            logr = lp.astype(np.float64) - buf.logp[idx].astype(np.float64)
            r = exp(logr)
            kls.append(seq_sum((r - 1.0) - logr) / k)
            clips.append(seq_sum(np.abs(r - 1.0) > cfg.clip_eps) / k)
            if cfg.optimizer == "adam":
                state["steps"][0] += 1
                adam_step(C, state["adam_m"].T, state["adam_v"].T, grad, int(state["steps"][0]),
                          lr, cfg)
            else:
                C -= np.float32(lr) * grad
            if learned:
                state["steps"][1] += 1
                adam_step(state["log_sigma"], state["sigma_m"], state["sigma_v"],
                          gls.astype(np.float64), int(state["steps"][1]), cfg.log_sigma_lr, cfg)
                np.maximum(state["log_sigma"], math.log(cfg.sigma_min), out=state["log_sigma"])
                state["sigma"][:] = exp(state["log_sigma"])
        epochs_run += 1
        if cfg.target_kl > 0 and seq_sum(kls) / len(kls) > cfg.target_kl:
            break
    return {"loss": float(loss), "approx_kl": seq_sum(kls) / len(kls),
            "clip_frac": seq_sum(clips) / len(clips), "epochs": epochs_run, "lr": lr}


def critic(state, buf, targets, cfg, plan, int16):
    """Passes of paper eq. 6 (hdpg/critic.py's and hdpg/q15/backend.py's update as they were)."""
    if not int16:
        for order in plan:
            kernels.critic_update(buf.cos, buf.sin, state["M_re"], state["M_im"], targets,
                                  cfg.critic_beta, rows=order)
        return
    D = buf.cos.shape[1]
    cq = np.rint(buf.cos * 32768.0).astype(np.int16)
    sq = np.rint(buf.sin * 32768.0).astype(np.int16)
    R, st = quantize_targets(targets), step_q(cfg.critic_beta, D)
    for order in plan:
        _q15.critic_update(cq, sq, state["W_re"], state["W_im"], R, st, W_FRAC, rows=order)


def critic_values(state, int16):
    """The float32 M_re, M_im the critic stands for."""
    if not int16:
        return state["M_re"], state["M_im"]
    D = state["W_re"].shape[0]
    return ((state["W_re"] * (D * 2.0 ** -W_FRAC)).astype(np.float32),
            (state["W_im"] * (D * 2.0 ** -W_FRAC)).astype(np.float32))


def copy_state(state):
    """A deep copy of a state dict (the Ct, adam_* views keep their layout)."""
    out = {}
    for k, v in state.items():
        out[k] = np.array(v, copy=True, order="C")
    return out


def config(**kw):
    """An HDPGConfig-like namespace (the reference reads only fields)."""
    from hdpg.config import HDPGConfig
    return SimpleNamespace(**{**HDPGConfig().to_dict(), **kw})
