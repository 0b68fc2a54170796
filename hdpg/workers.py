"""Collection across cores: K worker processes, each stepping its own env.

gymnasium's AsyncVectorEnv talks to its workers once per env step (an action
through a pipe, the observation back), which costs more than a MuJoCo step
on this machine (~250 µs per env step with K = 2, against ~125 µs for the
step itself). Here the exchange happens once per batch instead: each worker
holds its env and runs the single-env step loop of hdpg/collect.py (one
``kernels.act`` call, the pre-drawn noise, the clip, ``env.step``) for T steps,
writing straight into the rollout buffer, which lives in shared memory.
The main process copies the current model (C, M, normaliser) into shared
arrays before a batch, sends "collect T" to every worker and waits. With
``overlap_update`` it does not wait: it updates the model on the previous
batch (in a second buffer) while the workers collect this one; see
hdpg/agent.py, ``HDPG._learn_overlapped``.

Worker k owns rows ``t*K + k`` of the buffer, its env is reset with seed
``seed + k`` (as gymnasium's vector envs do), and episodes restart at once
after they end (gymnasium's same-step autoreset), so a run with workers gives
the same batches as one with ``SyncVectorEnv`` and the same seed.
"""
import mmap
import multiprocessing
import signal

import numpy as np


def shared_zeros(shape, dtype, order="C"):
    """A zeroed array in anonymous shared memory (inherited by forked workers)."""
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    buf = mmap.mmap(-1, max(size, 1))  # MAP_SHARED | MAP_ANONYMOUS
    return np.ndarray(shape, dtype, buffer=buf, order=order)


class WorkerPool:
    """K envs of one id in K processes; see the module docstring.

    It has the attributes the agent reads from a vector env (num_envs,
    single_observation_space, single_action_space, spec); the processes start
    at the first :meth:`start` (after the buffer and the shared model exist).
    """

    def __init__(self, env_id, num_envs):
        import gymnasium as gym

        from .env import route_mujoco_warnings
        route_mujoco_warnings()  # inherited by the forked workers
        self.env_id = env_id
        self.num_envs = int(num_envs)
        probe = gym.make(env_id)
        self.spec = probe.spec
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        probe.close()
        self.procs, self.conns = [], []
        self.shared = None
        self.precision = "float32"

    # ---- setup -----------------------------------------------------------
    def share_model(self, n, m, D, precision="float32"):
        """Shared arrays for what changes between batches: mean, inv_std, C and the
        critic's master copy (float32 M_re, M_im; int32 W_re, W_im for int16)."""
        critic = np.float32 if precision == "float32" else np.int32
        self.precision = precision
        self.shared = dict(mean=shared_zeros(n, np.float32), inv_std=shared_zeros(n, np.float32),
                           C=shared_zeros((D, m), np.float32, order="F"),
                           critic_re=shared_zeros(D, critic), critic_im=shared_zeros(D, critic))
        return self.shared

    def start(self, buffers, H, B, obs_clip):
        """Fork the workers over ``buffers`` (a list of rollout buffers allocated with
        :func:`shared_zeros`; a batch is collected into one of them)."""
        self.close()
        ctx = multiprocessing.get_context("fork")
        for k in range(self.num_envs):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, name=f"hdpg-env-{k}", daemon=True,
                            args=(child, k, self.num_envs, self.env_id, buffers, H, B,
                                  float(obs_clip), self.shared, self.precision))
            p.start()
            child.close()
            self.procs.append(p)
            self.conns.append(parent)

    def sync(self, mean, inv_std, C, critic_re, critic_im):
        """Copy the current model (a bound model's ``arrays``) into the shared arrays
        (before a batch)."""
        sh = self.shared
        sh["mean"][:] = mean
        sh["inv_std"][:] = inv_std
        sh["C"][:] = C
        sh["critic_re"][:] = critic_re
        sh["critic_im"][:] = critic_im

    # ---- commands --------------------------------------------------------
    def _all(self, cmd, arg):
        self._send(cmd, arg)
        return self._replies()

    def _send(self, cmd, arg):
        for c in self.conns:
            c.send((cmd, arg))

    def _replies(self):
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
        obs = self._all("reset", seed)
        return np.stack(obs), {}

    def collect(self, T, which=0):
        """Run T steps in every env into buffer ``which`` (the results are in the
        shared buffer)."""
        self.collect_start(T, which)
        self.collect_wait()

    def collect_start(self, T, which=0):
        """Start T steps in every env into buffer ``which``; returns at once."""
        self._send("collect", (int(T), int(which)))

    def collect_wait(self):
        """Wait for the batch :meth:`collect_start` started."""
        self._replies()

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


def _worker_main(conn, k, K, env_id, buffers, H, B, obs_clip, shared, precision):
    # Ctrl-C is the main process's business: it finishes the batch, then stops us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import gymnasium as gym

    from . import kernels
    from .backend import float32_model
    from .collect import ValueOf, collect_env_column
    kernels.set_num_threads(1)
    env = gym.make(env_id)
    space = env.action_space
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    clipped = np.zeros((1, buffers[0].m), np.float32)
    value_of = ValueOf(buffers[0].n, buffers[0].m, buffers[0].D)
    mean, inv_std, C = shared["mean"], shared["inv_std"], shared["C"]
    if precision == "float32":
        # The forward pass reads the shared arrays in place: bound once.
        model = float32_model(H, B, shared["critic_re"], shared["critic_im"], mean, inv_std,
                              obs_clip, C)
        samplers = [model.sampler(buf, low, high, clipped, K, k) for buf in buffers]
    else:
        # int16 quantises the model: bound again before each batch, as in the main process.
        from .q15.backend import Int16Backend
        backend = Int16Backend(H, B)
        backend.critic.W_re, backend.critic.W_im = shared["critic_re"], shared["critic_im"]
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
                T, which = arg
                if precision == "float32":
                    sample = samplers[which]
                else:
                    backend.model_changed()
                    model = backend.bind(mean, inv_std, obs_clip, C)
                    sample = model.sampler(buffers[which], low, high, clipped, K, k)
                obs = collect_env_column(env, buffers[which], k, sample, value_of,
                                         model.forward, obs, T, clipped)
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
