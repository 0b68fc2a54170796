"""Collecting a batch: the one step loop, and the collectors that feed it.

:func:`step_loop` is the hot path, written once: for each step of the batch,
one call of the model's sampler (hdpg/backend.py: the observation into the
rollout buffer, the fused forward pass writing the normalised observation,
cos P, sin P, μ and V into the buffer's rows, the pre-drawn noise added and the
clip to the action bounds; for float32 one C call, ``kernels.StepSampler``),
then the env's step and the reward. Episode ends go to an ``on_end`` callback,
so the loop does no per-step bookkeeping beyond that.

Three collectors run it:

- :class:`SingleEnvCollector`: one gymnasium env, in this process;
- :class:`VectorEnvCollector`: a gymnasium vector env (or an SB3 VecEnv);
- hdpg.workers.WorkerCollector: K worker processes, whose worker k runs
  :func:`collect_env_column` (the single-env loop over column k of a
  shared-memory buffer).

Each takes one batch with ``collect(buf, model, stop, merge, merge_every)``,
``model`` being what a backend's ``bind`` returns (hdpg.forward.BoundModel).
Episode returns are summed after the batch from the stored rewards, in the
order the steps happened (:func:`finished_episodes`), or taken from the env's
own reports where a Monitor wrapper gives them (:func:`monitor_info`).
"""
import numpy as np

from .errors import ObservationError
from .kernels import STATUS_NONFINITE
from .rollout import RolloutBuffer

__all__ = ["ObservationError", "step_loop", "Collector",
           "SingleEnvCollector", "VectorEnvCollector", "collect_env_column"]


def step_loop(T, obs, sample, step, on_end, env_action, rewards, stop, merge=None,
              merge_every=0, raw_rows=None):
    """Run T steps of a batch; return the observation after the last one, or None
    when ``stop[0]`` became true (the batch is then incomplete).

    sample(t, obs): step t's observation into the buffer, the forward pass, μ plus
    the pre-drawn noise and the clip into ``env_action`` (a backend's sampler);
    step(env_action): the env's step, returning gymnasium's 5-tuple (a vector
    collector folds its K flags into "some env terminated / truncated");
    on_end(t, obs, term, trunc, info) -> obs handles an episode end at step t.
    ``merge(steps_done)`` is called before steps every-1, 2·every-1, ... when
    ``merge_every`` > 0 (the in-batch normaliser merges), after that step's
    observation is copied into its rows ``raw_rows(t)``, so that the merge
    includes it.
    """
    merge_at = merge_every - 1 if merge_every else -1
    for t in range(T):
        if stop[0]:
            return None
        if t == merge_at:
            rows = raw_rows(t)
            np.copyto(rows, obs)
            merge(t + 1)
            merge_at += merge_every
            obs = rows
        sample(t, obs)
        obs, r, term, trunc, info = step(env_action)
        rewards[t] = r
        if term or trunc:
            obs = on_end(t, obs, term, trunc, info)
    return obs


def finished_episodes(rewards, ends, carry, lengths, monitored=None, by_env=False):
    """The episodes that ended in this batch, as SB3's ``ep_info_buffer`` holds them:
    a list of ``{"r": return, "l": length}``, in step order (env order within a step),
    or env by env with ``by_env``.

    rewards, ends: (T, K); carry (K, float64) and lengths (K, int64): the partial
    returns and lengths of the episodes running at the batch's start, updated in place
    to those running at its end. Each return is summed in step order, one addition per
    step. ``monitored`` maps (t, k) to the episode statistics the env itself reported
    at that end (a Monitor's or RecordEpisodeStatistics' ``info["episode"]``), which
    then stand for the episode: the env's own return, not the one of the rewards HDPG
    trains on (VecNormalize's, a reward wrapper's).
    """
    T, K = rewards.shape
    monitored = monitored or {}
    done = []
    for k in range(K):
        acc, length = float(carry[k]), int(lengths[k])
        for t, (r, end) in enumerate(zip(rewards[:, k].tolist(), ends[:, k].tolist())):
            acc += r
            length += 1
            if end:
                info = monitored.get((t, k)) or {"r": acc, "l": length}
                done.append((t, info))
                acc, length = 0.0, 0
        carry[k], lengths[k] = acc, length
    if not by_env:
        done.sort(key=lambda item: item[0])  # stable: env order within a step
    return [info for _, info in done]


def monitor_info(info, k=None):
    """``{"r", "l"}`` of the episode that env k (None: a single env) ended, as the env
    reported it in ``info["episode"]`` (SB3's Monitor; gymnasium's
    RecordEpisodeStatistics, whose vector form masks it with ``info["_episode"]``), or
    None when it reported none."""
    ep = info.get("episode") if isinstance(info, dict) else None
    if ep is None or "r" not in ep:
        return None
    mask = info.get("_episode")
    if k is not None and mask is not None and not mask[k]:
        return None
    i = 0 if k is None else k  # a vector env's statistics are arrays over its envs

    def value(key):
        v = np.asarray(ep.get(key, 0)).reshape(-1)
        return v[i] if v.size > 1 else v[0]
    return {"r": float(value("r")), "l": int(value("l"))}


def merge_rows(normalizer, buf):
    """merge(steps_done) for step_loop: merge the batch's raw observations so far into
    the normaliser's statistics (obs_norm_every; the kernel reads them in place)."""
    def merge(steps_done):
        upto = steps_done * buf.K
        if upto > buf.merged_rows:
            normalizer.update(buf.raw_obs[buf.merged_rows:upto])
            buf.merged_rows = upto
    return merge


class ValueOf:
    """V (or μ) of raw observation rows through a forward pass, into scratch rows kept
    per row count."""

    def __init__(self, n, m, D):
        self.n, self.m, self.D = n, m, D
        self._scratch = {}

    def _run(self, forward, rows):
        """The forward pass of ``rows`` into this row count's scratch; returns (μ, V)."""
        K = rows.shape[0]
        sc = self._scratch.get(K)
        if sc is None:
            n, m, D = self.n, self.m, self.D
            sc = self._scratch[K] = (
                np.zeros((K, n), np.float64), np.zeros((K, n), np.float32),
                np.zeros((K, D), np.float32), np.zeros((K, D), np.float32),
                np.zeros((K, m), np.float32), np.zeros(K, np.float32))
        o, s, c, si, mu, v = sc
        o[:] = rows
        forward(o, s, c, si, mu, v)
        return mu, v

    def __call__(self, forward, rows):
        """V (K, float64) of raw observation rows (K x n)."""
        return self._run(forward, rows)[1].astype(np.float64)

    def means(self, forward, rows):
        """μ (K x m, float64) of raw observation rows (K x n)."""
        return self._run(forward, rows)[0].astype(np.float64)


def nonfinite_error(e, steps):
    """An ObservationError when the kernel error ``e`` (hdpg.kernels.KernelError) says
    an observation held NaN or inf, else None."""
    if getattr(e, "status", None) == STATUS_NONFINITE:
        return ObservationError(f"the env returned an observation holding NaN or inf "
                                f"(in the batch from step {steps})")
    return None


class Collector:
    """The env, its current observations (K x n) and the returns of the running
    episodes: what carries over from one batch to the next."""

    def __init__(self, env, K, n, m, D):
        self.env = env
        self.K = int(K)
        self.n, self.m, self.D = n, m, D
        self.value_of = ValueOf(n, m, D)
        self.obs = None
        self.carry = np.zeros(self.K, np.float64)
        self.lengths = np.zeros(self.K, np.int64)
        self.monitored = {}  # (t, k) -> the env's own statistics of the episode ended there
        self.buffer = None

    def make_buffer(self, T):
        """The rollout buffer for batches of T steps (kept while T stays the same)."""
        if self.buffer is None or self.buffer.T != T:
            self.buffer = RolloutBuffer(T, self.K, self.n, self.m, self.D)
        return self.buffer

    def reset(self, seed):
        """Reset every env (episode returns start at 0)."""
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.array(obs, np.float64).reshape(self.K, self.n)
        self.carry[:] = 0.0
        self.lengths[:] = 0

    def collect(self, buf, model, stop, merge=None, merge_every=0):
        """Fill ``buf`` with one batch under ``model`` (a backend's BoundModel).

        Returns the finished episodes (:func:`finished_episodes`), or None when
        interrupted (``stop``).
        """
        self.monitored.clear()
        clipped = np.zeros((self.K, self.m), np.float32)
        sample = model.sampler(buf, *self.bounds, clipped, self.K, 0)
        K = self.K
        obs = step_loop(buf.T, self.obs, sample, self.step_fn(),
                        self.on_end_fn(buf, model.forward), self.env_action(clipped),
                        self.rewards_of(buf), stop, merge, merge_every,
                        lambda t: buf.raw_obs[t * K:(t + 1) * K])
        if obs is None:
            return None
        self.obs = np.array(obs, np.float64).reshape(self.K, self.n)
        buf.last_values[:] = self.value_of(model.forward, self.obs)
        return finished_episodes(buf.rewards, buf.terminated | buf.truncated, self.carry,
                                 self.lengths, self.monitored)


class SingleEnvCollector(Collector):
    """One gymnasium env in this process."""

    def __init__(self, env, n, m, D, act_low, act_high):
        super().__init__(env, 1, n, m, D)
        # float32 bounds and action (the Box's dtype), as the samplers take them.
        self.bounds = (act_low.astype(np.float32), act_high.astype(np.float32))

    def step_fn(self):
        return self.env.step

    def env_action(self, clipped):
        return clipped[0]

    def rewards_of(self, buf):
        return buf.rewards[:, 0]

    def on_end_fn(self, buf, forward):
        return single_env_on_end(self.env, buf, 0, self.value_of, forward, self.monitored)


class VectorEnvCollector(Collector):
    """A gymnasium vector env with same-step autoreset (its final observations in
    ``info["final_obs"]``; an SB3 VecEnv through hdpg.sb3env.SB3VecEnv), or with
    autoreset disabled or at the next step (``resets_here``: the step's observations
    are the final ones, and the ended envs are reset here; hdpg.env.resets_ended_envs)."""

    def __init__(self, env, K, n, m, D, act_low, act_high, resets_here):
        super().__init__(env, K, n, m, D)
        self.bounds = (act_low.astype(np.float32), act_high.astype(np.float32))
        self._flags = None
        self.resets_here = resets_here

    def step_fn(self):
        env = self.env

        def step(action):
            obs, r, term, trunc, info = env.step(action)
            self._flags = (term, trunc)
            return obs, r, bool(np.logical_or(term, trunc).any()), False, info
        return step

    def env_action(self, clipped):
        return clipped

    def rewards_of(self, buf):
        return buf.rewards

    def on_end_fn(self, buf, forward):
        value_of = self.value_of

        def on_end(t, obs, any_end, _, info):
            term, trunc = self._flags
            for k in np.flatnonzero(np.logical_or(term, trunc)):
                ep = monitor_info(info, k)
                if ep is not None:
                    self.monitored[(t, int(k))] = ep
            tr = np.logical_and(trunc, np.logical_not(term))
            buf.terminated[t] = term
            buf.truncated[t] = tr
            final = obs if self.resets_here else info["final_obs"]
            if tr.any():
                idx = np.flatnonzero(tr)
                rows = np.stack([np.asarray(final[k], np.float64) for k in idx])
                buf.trunc_values[t, idx] = value_of(forward, rows)
            if self.resets_here:  # reset the ended envs; the others keep their observation
                ended = np.logical_or(term, trunc)
                fresh, _ = self.env.reset(options={"reset_mask": ended})
                obs = np.where(ended[:, None], fresh, obs)
            return obs
        return on_end


def single_env_on_end(env, buf, k, value_of, forward, monitored=None):
    """on_end for env k of ``buf`` when that env is a plain gymnasium env: flag the
    end, bootstrap a truncation with V(final observation), note the env's own
    statistics of the episode into ``monitored`` (when it gives them), reset the env."""
    terminated, truncated = buf.terminated[:, k], buf.truncated[:, k]
    trunc_values = buf.trunc_values[:, k]

    def on_end(t, obs, term, trunc, info):
        if monitored is not None:
            ep = monitor_info(info)
            if ep is not None:
                monitored[(t, k)] = ep
        if term:
            terminated[t] = True
        else:
            truncated[t] = True
            trunc_values[t] = value_of(forward, np.asarray(obs, np.float64).reshape(1, -1))[0]
        obs, _ = env.reset()
        return obs
    return on_end


def collect_env_column(env, buf, k, sample, value_of, forward, obs, T, clipped):
    """Worker k's batch of T steps: the single-env step loop over column k of ``buf``
    (rows t·K + k; ``sample`` is bound to them). Returns the observation after the
    last step."""
    on_end = single_env_on_end(env, buf, k, value_of, forward)
    obs = step_loop(T, obs, sample, env.step, on_end, clipped[0], buf.rewards[:, k], (False,))
    obs = np.asarray(obs, np.float64)
    buf.last_values[k] = value_of(forward, obs.reshape(1, -1))[0]
    return obs
