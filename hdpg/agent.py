"""The HDPG agent, with the user API of Stable-Baselines3.

    model = HDPG("Walker2d-v4", dim=1500, seed=0)
    model.learn(1_000_000, progress_bar=True)
    model.save("model.npz")
    model = HDPG.load("model.npz")
    action, _ = model.predict(obs, deterministic=True)

One batch: draw the batch's Gaussian noise, collect ``update_every`` steps (one
fused ``kernels.act`` call per env step writes the normalised observation, its
encoding, μ and V straight into the rollout buffer), compute GAE returns with
SPEC.md's bootstrapping, update the actor (clipped ratio, analytic gradient),
the critic (eq. 6, shuffled epochs), then the observation statistics and σ.
"""
import collections
import json
import math
import signal
import sys
import threading
import time

import numpy as np

from . import __version__, kernels
from .actor import Actor
from .config import HDPGConfig
from .critic import Critic
from .encoder import Encoder
from .modelio import FORMAT_NAME, FORMAT_VERSION, ModelFormatError, load_model, save_model
from .normalizer import RunningNormalizer
from .rollout import RolloutBuffer, compute_returns
from .workers import WorkerPool, shared_zeros


class EnvError(ValueError):
    """The environment cannot be used: unknown id, not Box spaces, shapes that do not fit."""


class ObservationError(ValueError):
    """An observation holds NaN or inf (or has the wrong shape)."""


class ForcedStop(KeyboardInterrupt):
    """A second SIGINT during learn(): raised wherever the code was, so the model may be
    part-way through an update; do not checkpoint it."""


def _is_vector_env(env):
    import gymnasium as gym
    return isinstance(env, (gym.vector.VectorEnv, WorkerPool))


def make_env(env_id, num_envs=1, vectorization="workers"):
    """A gymnasium env (num_envs == 1), or for num_envs > 1: a WorkerPool
    ("workers", the default: one process per env, one exchange per batch), or a
    gymnasium AsyncVectorEnv / SyncVectorEnv ("async" / "sync", same-step autoreset).

    Raises EnvError for an unknown id.
    """
    import gymnasium as gym
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as e:
        raise EnvError(f"unknown env id {env_id!r} ({e})") from None
    if num_envs == 1:
        return gym.make(spec)
    if vectorization == "workers":
        return WorkerPool(env_id, num_envs)
    mode = gym.vector.AutoresetMode.SAME_STEP
    fns = [lambda: gym.make(spec) for _ in range(num_envs)]
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=mode)
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)


def _spaces(env):
    """(single observation space, single action space), checked to be Boxes."""
    import gymnasium as gym
    if _is_vector_env(env):
        obs_space, act_space = env.single_observation_space, env.single_action_space
    else:
        obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, gym.spaces.Box):
        raise EnvError(f"HDPG needs a continuous (Box) action space; this env has "
                       f"{type(act_space).__name__} {act_space}")
    if not isinstance(obs_space, gym.spaces.Box):
        raise EnvError(f"HDPG needs a Box observation space; this env has "
                       f"{type(obs_space).__name__}")
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise EnvError("HDPG needs finite action bounds")
    return obs_space, act_space


def _env_id(env):
    spec = getattr(env, "spec", None)
    if spec is None and _is_vector_env(env):  # the spec of its sub-envs
        try:
            spec = env.get_attr("spec")[0]
        except Exception:
            spec = None
    return getattr(spec, "id", None)


class HDPG:
    """Hyperdimensional policy-based RL agent (see the module docstring).

    Parameters
    ----------
    env : gymnasium env, gymnasium vector env (same-step autoreset), env id, or None
        (None only when loading a model for prediction).
    dim : hypervector dimension D (default by env id, see HDPGConfig.dim).
    seed : one integer from which H, B, the noise, the env resets and every
        shuffle are drawn (one np.random.Generator).
    num_envs : with an env id, the number of parallel envs (gymnasium vector env).
    preset : "default" or "paper" (HDPGConfig.preset).
    config : an HDPGConfig (then ``preset`` and ``hyperparameters`` must be empty).
    **hyperparameters : any HDPGConfig field.
    """

    def __init__(self, env, dim=None, seed=0, num_envs=1, preset="default", config=None,
                 vectorization="workers", verbose=0, _init_model=True, **hyperparameters):
        env_id = env if isinstance(env, str) else (_env_id(env) if env is not None else None)
        if config is not None:
            if hyperparameters:
                raise ValueError("pass either config or hyperparameters, not both")
            cfg = HDPGConfig.from_dict(config.to_dict())
        else:
            cfg = HDPGConfig.preset(preset, env_id=env_id, **hyperparameters)
        if dim is not None:
            if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim <= 0:
                raise ValueError(f"dim={dim!r}: must be a positive integer")
            cfg.dim = int(dim)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: must be a positive integer")
        self.config = cfg
        self.seed = int(seed)
        self.verbose = verbose
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed)))
        self.env = None
        self.env_id = None
        self._owns_env = False
        if isinstance(env, str):
            self.env_id = env
            env = make_env(env, int(num_envs), vectorization)
            self._owns_env = True
        if env is not None:
            self._attach(env)
        self.num_timesteps = 0
        self.num_updates = 0
        self.episodes = 0
        self.recent_returns = collections.deque(maxlen=100)
        self.last_stats = {}
        self._obs = None
        self._interrupted = [False]
        if _init_model:
            if env is None:
                raise ValueError("HDPG needs an env (or use HDPG.load)")
            self._init_model()

    # ------------------------------------------------------------------ env
    def _attach(self, env):
        obs_space, act_space = _spaces(env)
        if len(obs_space.shape) != 1 or len(act_space.shape) != 1:
            raise EnvError(f"HDPG needs 1-D Box spaces; got observations {obs_space.shape}, "
                           f"actions {act_space.shape}")
        self.env = env
        self.env_id = self.env_id or _env_id(env)
        self.num_envs = env.num_envs if _is_vector_env(env) else 1
        self.observation_space, self.action_space = obs_space, act_space
        self.n, self.m = obs_space.shape[0], act_space.shape[0]
        self.act_low = act_space.low.astype(np.float64)
        self.act_high = act_space.high.astype(np.float64)
        self._obs = None

    def set_env(self, env):
        """Attach an env to a loaded model (shapes must fit the model)."""
        if isinstance(env, str):
            env = make_env(env, 1)
            self._owns_env = True
        n, m = self.n, self.m
        lo, hi = self.act_low, self.act_high
        self._attach(env)
        if (self.n, self.m) != (n, m):
            shape_n, shape_m = self.n, self.m
            self.n, self.m = n, m
            raise EnvError(f"the model has observation size {n} and action size {m}; "
                           f"env {self.env_id} has {shape_n} and {shape_m}")
        if not (np.array_equal(lo, self.act_low) and np.array_equal(hi, self.act_high)):
            self.act_low, self.act_high = lo, hi
            raise EnvError(f"the model's action bounds differ from those of env {self.env_id}")

    def _init_model(self):
        cfg = self.config
        self.dim = cfg.dim_for(self.env_id)
        self.encoder = Encoder.random(self.n, self.dim, cfg.bandwidth, self.rng)
        self.actor = Actor(self.dim, self.m, cfg)
        self.critic = Critic(self.dim)
        self.normalizer = RunningNormalizer(self.n, cfg.obs_clip, enabled=cfg.normalize_obs)
        self.obs_low = self.observation_space.low.astype(np.float64)
        self.obs_high = self.observation_space.high.astype(np.float64)
        self._buffer = None
        self._use_precision()

    def _use_precision(self):
        """config.precision: 'int16' swaps in the fixed-point act and critic of
        hdpg/quant_train.py (same interfaces as kernels.act and Critic)."""
        self._act = kernels.act
        if self.config.precision == "int16":
            from .quant_train import Q15Training
            q = Q15Training(self)
            q.critic.load_float(self.critic.M_re, self.critic.M_im)
            self._q15, self.critic, self._act = q, q.critic, q.act

    # --------------------------------------------------------------- learn
    def learn(self, total_timesteps, progress_bar=False, callback=None, log_interval=None):
        """Train for ``total_timesteps`` more env steps (counted over all envs).

        Steps come in batches of ``update_every`` (the last one shorter if needed)
        and each batch ends with one update. ``callback(model, stats)`` is called
        after every update (``stats``: a dict of diagnostics); returning False stops.
        SIGINT during learn() finishes the running update or drops the partial
        batch (the model stays at the last update), then raises KeyboardInterrupt,
        so a checkpoint saved afterwards is consistent. Returns self.
        """
        if isinstance(total_timesteps, bool) or int(total_timesteps) != total_timesteps \
                or total_timesteps <= 0:
            raise ValueError(f"total_timesteps={total_timesteps!r}: must be a positive integer")
        if self.env is None:
            if not self.env_id:
                raise ValueError("this model has no env; pass one with set_env()")
            self.set_env(self.env_id)
        cfg = self.config
        K = self.num_envs
        T_full = -(-cfg.update_every // K)
        pool = self.env if isinstance(self.env, WorkerPool) else None
        if self._buffer is None or self._buffer.T != T_full or self._buffer.K != K \
                or (pool is not None and getattr(self, "_pool_buffer", None) is not self._buffer):
            self._buffer = RolloutBuffer(T_full, K, self.n, self.m, self.dim,
                                         alloc=shared_zeros if pool is not None else np.zeros)
            if pool is not None:  # fork the workers over the new (shared) buffer
                pool.share_model(self.n, self.m, self.dim)
                pool.start(self._buffer, self.encoder.H, self.encoder.B, self.normalizer.clip)
                self._pool_buffer = self._buffer
                self._obs = None
        target = self.num_timesteps + int(total_timesteps)
        bar = _ProgressBar(int(total_timesteps)) if progress_bar else None
        start_steps, t0 = self.num_timesteps, time.perf_counter()
        self._interrupted[0] = False
        old_handler = self._install_sigint()
        try:
            if self._obs is None:
                self._reset_envs()
            while self.num_timesteps < target:
                T = min(T_full, -(-(target - self.num_timesteps) // K))
                buf = self._buffer.truncate(T)
                rng_state = self.rng.bit_generator.state
                norm_state = self.normalizer.state() if cfg.obs_norm_every else None
                done = self._collect(buf)
                if not done:  # interrupted mid-batch: nothing of it is kept
                    self.rng.bit_generator.state = rng_state
                    if norm_state is not None:
                        self.normalizer.set_state(*norm_state.values())
                    self._norm_merged = 0
                    break
                stats = self._update(buf)
                elapsed = time.perf_counter() - t0
                stats["steps_per_s"] = (self.num_timesteps - start_steps) / max(elapsed, 1e-9)
                self.last_stats = stats
                if bar is not None:
                    bar.update(self.num_timesteps - start_steps, stats)
                if callback is not None and callback(self, stats) is False:
                    break
                if self._interrupted[0]:
                    break
        finally:
            self._restore_sigint(old_handler)
            if bar is not None:
                bar.close()
        if self._interrupted[0]:
            self._obs = None  # the envs are mid-episode; start afresh next time
            raise KeyboardInterrupt
        return self

    def _install_sigint(self):
        if threading.current_thread() is not threading.main_thread():
            return None
        flag = self._interrupted

        def handler(signum, frame):
            if flag[0]:  # a second Ctrl-C: stop now, wherever we are
                raise ForcedStop
            flag[0] = True
        return signal.signal(signal.SIGINT, handler)

    @staticmethod
    def _restore_sigint(old):
        if old is not None:
            signal.signal(signal.SIGINT, old)

    def _reset_envs(self):
        seed = int(self.rng.integers(2 ** 31 - 1))
        obs, _ = self.env.reset(seed=seed)
        self._obs = np.array(obs, np.float64).reshape(self.num_envs, self.n)
        self._ep_ret = np.zeros(self.num_envs, np.float64)
        self._ep_len = np.zeros(self.num_envs, np.int64)

    def _begin_batch(self, buf):
        """Pre-draw the batch's noise and its log-probabilities (σ is fixed for the batch)."""
        actor = self.actor
        if self.config.sigma_mode == "schedule":
            actor.set_sigma(actor.scheduled_sigma(self.num_timesteps))
        eps = self.rng.standard_normal((buf.N, self.m))
        buf.logp[:] = actor.log_prob_of_noise(eps)
        np.multiply(eps, actor.sigma, out=eps)
        buf.noise[:] = eps
        buf.reset()

    def _collect(self, buf):
        """Fill ``buf``; False when interrupted (SIGINT) before the batch was complete."""
        self._begin_batch(buf)
        try:
            if isinstance(self.env, WorkerPool):
                ok = self._collect_workers(buf)
            elif self.num_envs == 1 and not _is_vector_env(self.env):
                ok = self._collect_single(buf)
            else:
                ok = self._collect_vector(buf)
        except ValueError as e:
            if "nan" in str(e).lower() or "inf" in str(e).lower():
                raise ObservationError(f"the env returned an observation holding NaN or inf "
                                       f"(in the batch from step {self.num_timesteps})") from None
            raise
        return ok

    def _kernel_args(self):
        norm, enc = self.normalizer, self.encoder
        return (norm.mean32, norm.inv_std32, np.float32(norm.clip), enc.H, enc.B, self.actor.C,
                self.critic.M_re, self.critic.M_im)

    def _scratch(self, K):
        sc = getattr(self, "_scratch_bufs", None)
        if sc is None or sc[0].shape[0] != K:
            sc = (np.zeros((K, self.n), np.float64), np.zeros((K, self.n), np.float32),
                  np.zeros((K, self.dim), np.float32), np.zeros((K, self.dim), np.float32),
                  np.zeros((K, self.m), np.float32), np.zeros(K, np.float32))
            self._scratch_bufs = sc
        return sc

    def _value_of(self, obs_rows):
        """V of raw observations (K x n) with the act kernel, into scratch rows."""
        K = obs_rows.shape[0]
        o, s, c, si, mu, v = self._scratch(K)
        o[:] = obs_rows
        mean, inv, clip, H, B, C, Mre, Mim = self._kernel_args()
        self._act(o, mean, inv, clip, H, B, C, Mre, Mim, s, c, si, mu, v)
        return v.astype(np.float64)

    def _collect_single(self, buf):
        # The hot path: one kernel call and a few in-place ufuncs per step.
        env = self.env
        act = self._act
        mean, inv, clip, H, B, C, Mre, Mim = self._kernel_args()
        # Bounds and the env's action in float32 (the Box's dtype): a ufunc over mixed
        # dtypes costs twice as much per call as one over a single dtype.
        low = self.act_low.astype(np.float32).reshape(1, -1)
        high = self.act_high.astype(np.float32).reshape(1, -1)
        env_action2 = np.zeros((1, self.m), np.float32)
        env_action = env_action2[0]
        minimum, maximum, add, copyto = np.minimum, np.maximum, np.add, np.copyto
        rewards = buf.rewards[:, 0]
        terminated, truncated = buf.terminated[:, 0], buf.truncated[:, 0]
        trunc_values = buf.trunc_values[:, 0]
        stop = self._interrupted
        obs = self._obs[0]
        ep_ret, ep_len = float(self._ep_ret[0]), int(self._ep_len[0])
        finished = []
        every, merge_at = self._norm_merge_plan()
        for t, (o, s, c, si, mu, v, a, noise) in enumerate(buf.step_views):
            if stop[0]:
                return False
            copyto(o, obs)
            if t == merge_at:
                self._merge_obs(buf, t + 1)
                merge_at += every
            act(o, mean, inv, clip, H, B, C, Mre, Mim, s, c, si, mu, v)
            add(mu, noise, out=a)
            maximum(a, low, out=env_action2)
            minimum(env_action2, high, out=env_action2)
            obs, r, term, trunc, _ = env.step(env_action)
            rewards[t] = r
            ep_ret += r
            ep_len += 1
            if term or trunc:
                if term:
                    terminated[t] = True
                else:
                    truncated[t] = True
                    trunc_values[t] = self._value_of(np.asarray(obs, np.float64).reshape(1, -1))[0]
                finished.append(ep_ret)
                ep_ret, ep_len = 0.0, 0
                obs, _ = env.reset()
        obs = np.asarray(obs, np.float64)
        self._obs = obs.reshape(1, -1).copy()
        self._ep_ret[0], self._ep_len[0] = ep_ret, ep_len
        self.recent_returns.extend(finished)
        self.episodes += len(finished)
        self.num_timesteps += buf.T
        buf.last_values[:] = self._value_of(self._obs)
        return True

    def _norm_merge_plan(self):
        """(every, first step) of in-batch statistics merges, and reset their count.

        obs_norm_every = k > 0: rows [merged, t] are merged into the statistics at
        steps k-1, 2k-1, ... (before that step is normalised); the kernel reads
        mean/inv_std in place. The rest of the batch is merged after the update.
        k = 0: no merges during collection (first step -1 is never reached).
        """
        every = self.config.obs_norm_every if self.normalizer.enabled else 0
        self._norm_merged = 0
        return every, (every - 1 if every else -1)

    def _merge_obs(self, buf, upto):
        """Merge raw observation rows [merged, upto) of the batch into the statistics."""
        if upto > self._norm_merged:
            self.normalizer.update(buf.raw_obs[self._norm_merged:upto])
            self._norm_merged = upto

    def _collect_vector(self, buf):
        env = self.env
        K = self.num_envs
        act = self._act
        mean, inv, clip, H, B, C, Mre, Mim = self._kernel_args()
        low = self.act_low.astype(np.float32)
        high = self.act_high.astype(np.float32)
        env_action = np.zeros((K, self.m), np.float32)
        stop = self._interrupted
        obs = self._obs
        finished = []
        every, merge_at = self._norm_merge_plan()
        for t, (o, s, c, si, mu, v, a, noise) in enumerate(buf.step_views):
            if stop[0]:
                return False
            np.copyto(o, obs)
            if t == merge_at:
                self._merge_obs(buf, (t + 1) * K)
                merge_at += every
            act(o, mean, inv, clip, H, B, C, Mre, Mim, s, c, si, mu, v)
            np.add(mu, noise, out=a)
            np.maximum(a, low, out=env_action)
            np.minimum(env_action, high, out=env_action)
            obs, r, term, trunc, info = env.step(env_action)
            buf.rewards[t] = r
            self._ep_ret += r
            self._ep_len += 1
            ended = np.logical_or(term, trunc)
            if ended.any():
                tr = np.logical_and(trunc, np.logical_not(term))
                buf.terminated[t] = term
                buf.truncated[t] = tr
                if tr.any():
                    final = info["final_obs"]
                    idx = np.flatnonzero(tr)
                    rows = np.stack([np.asarray(final[k], np.float64) for k in idx])
                    buf.trunc_values[t, idx] = self._value_of(rows)
                for k in np.flatnonzero(ended):
                    finished.append(float(self._ep_ret[k]))
                    self._ep_ret[k] = 0.0
                    self._ep_len[k] = 0
            obs = np.asarray(obs, np.float64)
        # Episodes count only once the batch is complete (an interrupted batch is dropped).
        self.recent_returns.extend(finished)
        self.episodes += len(finished)
        self._obs = np.array(obs, np.float64).reshape(K, self.n)
        self.num_timesteps += buf.T * K
        buf.last_values[:] = self._value_of(self._obs)
        return True

    def _collect_workers(self, buf):
        pool = self.env
        norm = self.normalizer
        if self.config.obs_norm_every and norm.enabled:
            raise ValueError("obs_norm_every > 0 is not supported with worker processes "
                             "(--num-envs K > 1 with vectorization='workers'); use 0")
        pool.sync(norm.mean32, norm.inv_std32, self.actor.C, self.critic.M_re, self.critic.M_im)
        finished = pool.collect(buf.T)  # the batch always completes (SIGINT waits for it)
        for returns in finished:
            self.recent_returns.extend(returns)
            self.episodes += len(returns)
        self.num_timesteps += buf.T * self.num_envs
        self._obs = True  # the workers hold the observations
        return True

    def _update(self, buf):
        cfg = self.config
        t0 = time.perf_counter()
        T, K = buf.T, buf.K
        returns, adv = compute_returns(buf.rewards, buf.values.reshape(T, K), buf.terminated,
                                       buf.truncated, buf.trunc_values, buf.last_values,
                                       cfg.gamma, cfg.gae_lambda)
        if cfg.critic_target == "mc" and cfg.gae_lambda != 1.0:
            returns, _ = compute_returns(buf.rewards, buf.values.reshape(T, K), buf.terminated,
                                         buf.truncated, buf.trunc_values, buf.last_values,
                                         cfg.gamma, 1.0)
        returns = returns.reshape(-1)
        adv = adv.reshape(-1)
        values = buf.values.astype(np.float64)
        var_r = returns.var()
        explained_var = float(1.0 - (returns - values).var() / var_r) if var_r > 0 else float("nan")
        if cfg.norm_adv:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        adv32 = adv.astype(np.float32)
        returns32 = returns.astype(np.float32)
        # The actor and critic updates are independent given the advantages (both
        # read the batch, neither reads the other's model), so the critic runs in a
        # second thread while the actor runs here: the kernels release the GIL.
        # Its visiting order is drawn first, so the random stream (and the result)
        # is the same as running the two one after the other.
        plan = Critic.plan(buf.N, cfg.critic_epochs, self.rng if cfg.critic_shuffle else None,
                           cfg.critic_shuffle_block)
        t1 = time.perf_counter()
        critic_job = _Job(self.critic.update, buf.cos, buf.sin, returns32, cfg.critic_beta, plan)
        if cfg.parallel_update:
            critic_job.start()
        stats = self.actor.update(buf.cos, buf.actions, buf.logp, adv32, self.rng)
        t2 = time.perf_counter()
        critic_job.join() if cfg.parallel_update else critic_job.run()
        t3 = time.perf_counter()
        merged = getattr(self, "_norm_merged", 0)
        self.normalizer.update(buf.raw_obs[merged:])
        self._norm_merged = 0
        self.num_updates += 1
        stats.update(
            env_steps=self.num_timesteps, updates=self.num_updates, episodes=self.episodes,
            mean_return_100=self.mean_return_100, sigma=float(self.actor.sigma.mean()),
            explained_variance=explained_var, returns_s=t1 - t0, actor_s=t2 - t1,
            critic_s=critic_job.seconds, critic_wait_s=t3 - t2, update_s=time.perf_counter() - t0)
        return stats

    @property
    def mean_return_100(self):
        return float(np.mean(self.recent_returns)) if self.recent_returns else float("nan")

    # ------------------------------------------------------------- predict
    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """SB3's predict: actions (clipped to the bounds) for one or a batch of observations.

        ``observation`` is (n,) or (K, n); returns ``(action, state)`` with action
        (m,) or (K, m) of the action space's dtype; ``state`` is passed through
        (HDPG has no recurrent state). Stochastic actions draw from a generator
        of their own, so predicting never changes training's random stream.
        """
        obs = np.asarray(observation, np.float64)
        single = obs.ndim == 1
        rows = obs.reshape(1, -1) if single else obs
        if rows.ndim != 2 or rows.shape[1] != self.n:
            raise ObservationError(f"observation of shape {obs.shape} does not fit this model "
                                   f"(observation size {self.n})")
        if not np.all(np.isfinite(rows)):
            raise ObservationError("observation holds NaN or inf")
        mu = self.action_mean(rows)
        if not deterministic:
            rng = getattr(self, "_predict_rng", None)
            if rng is None:
                rng = self._predict_rng = np.random.default_rng([self.seed, 1])
            mu = mu + self.actor.sigma * rng.standard_normal(mu.shape)
        action = np.clip(mu, self.act_low, self.act_high).astype(self.action_space.dtype)
        return (action[0] if single else action), state

    def action_mean(self, obs_rows):
        """μ (K x m, float64) for raw observations (K x n), with the act kernel."""
        rows = np.ascontiguousarray(obs_rows, np.float64)
        K = rows.shape[0]
        s = np.empty((K, self.n), np.float32)
        c = np.empty((K, self.dim), np.float32)
        si = np.empty((K, self.dim), np.float32)
        mu = np.empty((K, self.m), np.float32)
        v = np.empty(K, np.float32)
        mean, inv, clip, H, B, C, Mre, Mim = self._kernel_args()
        try:
            self._act(rows, mean, inv, clip, H, B, C, Mre, Mim, s, c, si, mu, v)
        except ValueError as e:
            raise ObservationError(f"observation rejected: {e}") from None
        return mu.astype(np.float64)

    def policy(self, precision="float32"):
        """A deterministic policy ``f(obs_rows (K x n)) -> actions (K x m)`` at ``precision``.

        "float32" runs the float kernels; "int16" quantises this model with
        ``hdpg.quant.QuantizedPolicy`` (the FPGA fixed-point model,
        docs/fixed-point.md). Actions are clipped to the bounds either way.
        """
        if precision == "float32":
            return lambda rows: np.clip(self.action_mean(rows), self.act_low, self.act_high)
        if precision == "int16":
            if not self.config.normalize_obs:
                raise ValueError("int16 needs a model trained with observation normalisation")
            try:
                from .q15.policy import QuantizedPolicy
            except ImportError as e:
                raise ValueError(f"precision int16 is not available ({e})") from None
            arrays, _ = self._arrays_and_meta()
            qp = QuantizedPolicy.from_arrays(arrays, self.config.obs_clip)

            def int16_policy(rows):
                rows = np.asarray(rows, np.float64)
                if not np.all(np.isfinite(rows)):
                    raise ObservationError("observation holds NaN or inf")
                return np.clip(qp.predict(rows).astype(np.float64), self.act_low, self.act_high)
            return int16_policy
        raise ValueError(f"unknown precision {precision!r} (float32 or int16)")

    # ------------------------------------------------------------ save/load
    def _arrays_and_meta(self):
        a = self.actor
        arrays = {
            "H": self.encoder.H, "B": self.encoder.B, "C": a.C,
            "M_re": self.critic.M_re, "M_im": self.critic.M_im,
            "log_sigma": a.log_sigma.astype(np.float64),
            "obs_mean": self.normalizer.mean, "obs_var": self.normalizer.var,
            "obs_low": self.obs_low, "obs_high": self.obs_high,
            "act_low": self.act_low, "act_high": self.act_high,
            "adam_m": a.opt.m, "adam_v": a.opt.v,
            "adam_sigma_m": a.opt_sigma.m, "adam_sigma_v": a.opt_sigma.v,
            "recent_returns": np.array(self.recent_returns, np.float64),
        }
        meta = {
            "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "hdpg_version": __version__,
            "env_id": self.env_id, "obs_shape": [self.n], "action_shape": [self.m],
            "dim": self.dim, "config": self.config.to_dict(),
            "obs_count": self.normalizer.count, "sigma": [float(x) for x in a.sigma],
            "num_timesteps": self.num_timesteps, "num_updates": self.num_updates,
            "episodes": self.episodes, "seed": self.seed,
            "rng_state": self.rng.bit_generator.state,
            "adam_t": a.opt.t, "adam_sigma_t": a.opt_sigma.t,
            "num_envs": getattr(self, "num_envs", 1),
        }
        return arrays, meta

    def save(self, path):
        """Write the model to ``path`` (model.npz format, atomically)."""
        arrays, meta = self._arrays_and_meta()
        save_model(path, arrays, meta)

    @classmethod
    def load(cls, path, env=None, num_envs=None, **kwargs):
        """Load a model saved by :meth:`save`.

        ``env`` (an env, an id, or None) is attached when given; its shapes must
        fit the model (EnvError otherwise). Without one the model predicts, and
        ``learn`` makes the env from the stored id. Raises FileNotFoundError or
        hdpg.modelio.ModelFormatError for a missing or bad file.
        """
        arrays, meta = load_model(path)
        try:
            cfg = HDPGConfig.from_dict(meta["config"])
        except (TypeError, ValueError) as e:
            raise ModelFormatError(f"{path}: bad hyperparameters ({e})") from None
        for k, v in kwargs.items():  # overrides, e.g. a longer run with another setting
            if not hasattr(cfg, k):
                raise ValueError(f"unknown hyperparameter {k!r}")
            setattr(cfg, k, v)
        cfg.validate()
        self = cls(None, seed=meta["seed"], config=cfg, _init_model=False)
        self.env_id = meta["env_id"]
        self.n, self.m = int(meta["obs_shape"][0]), int(meta["action_shape"][0])
        self.dim = int(meta["dim"])
        self.num_envs = 1
        self.act_low, self.act_high = arrays["act_low"], arrays["act_high"]
        self.obs_low, self.obs_high = arrays["obs_low"], arrays["obs_high"]
        import gymnasium as gym
        self.observation_space = gym.spaces.Box(self.obs_low, self.obs_high, dtype=np.float64)
        self.action_space = gym.spaces.Box(self.act_low.astype(np.float32),
                                           self.act_high.astype(np.float32), dtype=np.float32)
        self.encoder = Encoder(arrays["H"], arrays["B"])
        self.actor = Actor(self.dim, self.m, cfg)
        self.actor.C[:] = arrays["C"]
        self.actor.log_sigma[:] = arrays["log_sigma"]
        self.actor.sigma32[:] = np.exp(arrays["log_sigma"])
        self.actor.opt.m[:], self.actor.opt.v[:] = arrays["adam_m"], arrays["adam_v"]
        self.actor.opt.t = int(meta["adam_t"])
        self.actor.opt_sigma.m[:] = arrays["adam_sigma_m"]
        self.actor.opt_sigma.v[:] = arrays["adam_sigma_v"]
        self.actor.opt_sigma.t = int(meta["adam_sigma_t"])
        self.critic = Critic(self.dim)
        self.critic.M_re[:], self.critic.M_im[:] = arrays["M_re"], arrays["M_im"]
        self.normalizer = RunningNormalizer(self.n, cfg.obs_clip, enabled=cfg.normalize_obs)
        self.normalizer.set_state(arrays["obs_mean"], arrays["obs_var"], meta["obs_count"])
        self._use_precision()
        self.num_timesteps = int(meta["num_timesteps"])
        self.num_updates = int(meta["num_updates"])
        self.episodes = int(meta["episodes"])
        self.recent_returns.extend(arrays["recent_returns"].tolist())
        try:
            self.rng.bit_generator.state = meta["rng_state"]
        except (TypeError, ValueError, KeyError) as e:
            raise ModelFormatError(f"{path}: bad RNG state ({e})") from None
        self._buffer = None
        self.meta = meta
        if env is not None:
            if isinstance(env, str) and num_envs and num_envs > 1:
                self.env_id = env
                env = make_env(env, num_envs)
                self._owns_env = True
            self.set_env(env)
        return self

    def close(self):
        """Close the env if this model made it."""
        if self.env is not None and self._owns_env:
            try:
                self.env.close()
            except Exception:  # a vector env whose workers died on SIGINT
                pass
        self.env = None

    def __repr__(self):
        return (f"HDPG(env={self.env_id!r}, dim={getattr(self, 'dim', None)}, "
                f"steps={self.num_timesteps})")


class _Job:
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


class _ProgressBar:
    """A one-line progress bar on stderr (no dependency), redrawn once per update."""

    def __init__(self, total, stream=None, width=28):
        self.total, self.width = max(1, total), width
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self._last = 0.0

    def update(self, done, stats):
        now = time.perf_counter()
        final = done >= self.total
        if not self.tty and not final and now - self._last < 10:
            return
        self._last = now
        frac = min(1.0, done / self.total)
        fill = int(self.width * frac)
        ret = stats.get("mean_return_100", float("nan"))
        line = (f"[{'#' * fill}{'.' * (self.width - fill)}] {done}/{self.total} "
                f"{stats.get('steps_per_s', 0):.0f} steps/s  mean return {ret:.1f}  "
                f"sigma {stats.get('sigma', float('nan')):.3f}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
