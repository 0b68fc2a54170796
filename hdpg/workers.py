"""Collection across cores: K worker processes, each stepping its own env.

gymnasium's AsyncVectorEnv talks to its workers once per env step (an action
through a pipe, the observation back), which costs more than a MuJoCo step
on this machine (~250 µs per env step with K = 2, against ~125 µs for the
step itself). Here the exchange happens once per batch instead: each worker
holds its env and runs the single-env step loop of hdpg/collect.py (one
``kernels.act`` call, the pre-drawn noise, the clip, ``env.step``) for T steps,
writing straight into the rollout buffer, which lives in shared memory.

Two parts: :class:`WorkerPool` is the env (its spaces and id, the processes),
:class:`WorkerCollector` collects a batch with it. Before a batch the collector
copies the model's arrays (a bound model's ``arrays``: C, the normaliser, the
critic's master copy) into shared memory; each worker holds the main process's
backend (inherited by fork), with its critic's master copy in that shared
memory, and binds it over the shared arrays before each batch: the same bind and
sampler as the main process, in either precision.

Worker k owns rows ``t*K + k`` of the buffer, its env is reset with seed
``seed + k`` (as gymnasium's vector envs do), and episodes restart at once
after they end (gymnasium's same-step autoreset), so a run with workers gives
the same batches as one with ``SyncVectorEnv`` and the same seed.
"""
import mmap
import multiprocessing
import signal

import numpy as np

from .collect import Collector, ValueOf, collect_env_column, finished_episodes
from .rollout import RolloutBuffer


def shared_zeros(shape, dtype, order="C"):
    """A zeroed array in anonymous shared memory (inherited by forked workers)."""
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    buf = mmap.mmap(-1, max(size, 1))  # MAP_SHARED | MAP_ANONYMOUS
    return np.ndarray(shape, dtype, buffer=buf, order=order)


# One message wherever obs_norm_every meets worker processes (they normalise with the
# statistics they were sent, once per batch).
NO_MERGE_IN_WORKERS = ("obs_norm_every > 0 is not supported with worker processes "
                       "(--num-envs K > 1 with vectorization='workers'); use 0")

class WorkerPool:
    """K envs of one id in K processes; see the module docstring.

    It has the attributes the agent reads from a vector env (num_envs,
    single_observation_space, single_action_space, spec); the processes start
    at :meth:`start` (made by :class:`WorkerCollector`, once the buffer and the
    shared model exist). Made by hdpg.env.make_env.
    """

    def __init__(self, spec, num_envs, env_kwargs=None):
        import gymnasium as gym
        self.env_spec, self.env_kwargs = spec, dict(env_kwargs or {})
        self.num_envs = int(num_envs)
        probe = gym.make(spec, **self.env_kwargs)
        self.spec = probe.spec
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        probe.close()
        self.procs, self.conns = [], []

    def start(self, buffers, backend, shared, obs_clip):
        """Fork the workers over ``buffers`` (rollout buffers allocated with
        :func:`shared_zeros`), each with ``backend`` bound over the ``shared`` arrays."""
        self.close()
        ctx = multiprocessing.get_context("fork")
        for k in range(self.num_envs):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, name=f"hdpg-env-{k}", daemon=True,
                            args=(child, k, self.num_envs, self.env_spec, self.env_kwargs,
                                  buffers, backend, shared, float(obs_clip)))
            p.start()
            child.close()
            self.procs.append(p)
            self.conns.append(parent)

    def send(self, cmd, arg):
        for c in self.conns:
            c.send((cmd, arg))

    def replies(self):
        """Every worker's answer to the last command; a worker's error raised here."""
        replies = []
        for k, c in enumerate(self.conns):
            try:
                replies.append(c.recv())
            except EOFError:
                raise RuntimeError(f"env worker {k} died") from None
        for status, payload in replies:
            if status == "error":
                raise payload
        return [payload for _, payload in replies]

    def reset(self, seed=None):
        """Reset every env (env k with seed + k); returns the observations (K x n)."""
        self.send("reset", seed)
        return np.stack(self.replies()), {}

    def close(self):
        for c in self.conns:
            try:
                c.send(("close", None))
            except (OSError, BrokenPipeError):
                pass
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
        for c in self.conns:
            c.close()
        self.procs, self.conns = [], []


class WorkerCollector(Collector):
    """Collects a batch with a WorkerPool: the workers run the step loop themselves
    over a shared buffer; the model's arrays are copied into shared memory before
    each batch."""

    def __init__(self, pool, n, m, D, backend, obs_clip):
        super().__init__(pool, pool.num_envs, n, m, D)
        self.backend, self.obs_clip = backend, obs_clip
        self.shared = None

    def make_buffer(self, T):
        """A shared-memory buffer of T steps, and the workers forked anew over it when
        it changes."""
        if self.buffer is None or self.buffer.T != T:
            self.buffer = RolloutBuffer(T, self.K, self.n, self.m, self.D, alloc=shared_zeros)
            re, im = self.backend.critic.master
            self.shared = dict(mean=shared_zeros(self.n, np.float32),
                               inv_std=shared_zeros(self.n, np.float32),
                               C=shared_zeros((self.D, self.m), np.float32, order="F"),
                               critic_re=shared_zeros(self.D, re.dtype),
                               critic_im=shared_zeros(self.D, im.dtype))
            self.env.start([self.buffer], self.backend, self.shared, self.obs_clip)
            self.obs = None
        return self.buffer

    def collect(self, buf, model, stop, merge=None, merge_every=0):
        """One batch: the model into shared memory, every worker's T steps (the batch
        always completes: SIGINT waits for it); the finished episodes
        (hdpg.collect.finished_episodes)."""
        if merge_every:  # a config changed after the env was attached (make_collector)
            raise ValueError(NO_MERGE_IN_WORKERS)
        for name, a in zip(("mean", "inv_std", "C", "critic_re", "critic_im"), model.arrays):
            self.shared[name][...] = a
        self.env.send("collect", int(buf.T))
        self.env.replies()
        self.obs = True  # the workers hold the observations
        return finished_episodes(buf.rewards, buf.terminated | buf.truncated, self.carry,
                                 self.lengths, by_env=True)


def _worker_main(conn, k, K, env_spec, env_kwargs, buffers, backend, shared, obs_clip):
    # Ctrl-C is the main process's business: it finishes the batch, then stops us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import gymnasium as gym

    from . import kernels
    kernels.set_num_threads(1)
    env = gym.make(env_spec, **env_kwargs)
    space = env.action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    buf = buffers[0]
    clipped = np.zeros((1, buf.m), np.float32)
    value_of = ValueOf(buf.n, buf.m, buf.D)
    # This process's copy of the backend: its critic reads the shared master copy.
    backend.critic.attach(shared["critic_re"], shared["critic_im"])
    obs = None
    while True:
        try:
            cmd, arg = conn.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            if cmd == "close":
                break
            if cmd == "reset":
                obs, _ = env.reset(seed=None if arg is None else arg + k)
                obs = np.asarray(obs, np.float64)
                conn.send(("ok", obs.copy()))
            elif cmd == "collect":
                model = backend.bind(shared["mean"], shared["inv_std"], obs_clip, shared["C"])
                sample = model.sampler(buf, low, high, clipped, K, k)
                obs = collect_env_column(env, buf, k, sample, value_of, model.forward, obs,
                                         arg, clipped)
                conn.send(("ok", None))
            else:
                conn.send(("error", RuntimeError(f"unknown command {cmd!r}")))
        except Exception as e:  # sent to the main process, raised there
            try:
                conn.send(("error", e))
            except Exception:
                conn.send(("error", RuntimeError(f"{type(e).__name__}: {e}")))
    env.close()
    conn.close()
