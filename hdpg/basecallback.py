"""The callback framework of :meth:`HDPG.learn` (see :mod:`hdpg.callbacks` for the
calling order): :class:`BaseCallback`, :class:`CallbackList`,
:class:`FunctionCallback`, and :class:`SB3Callback`, which runs one of
Stable-Baselines3's callbacks with the locals it reads. The callbacks themselves
and :func:`hdpg.callbacks.make_callback` are in :mod:`hdpg.callbacks`; everything
here is importable from there too.
"""
import sys


class BaseCallback:
    """Base class of the callbacks of :meth:`HDPG.learn` (SB3's, once per update).

    Subclasses override the underscore hooks; ``learn()`` calls the public ones.
    Attributes: ``model`` (set by :meth:`init_callback`), ``n_calls`` (updates seen,
    over every learn() call), ``num_timesteps`` (the model's, at the last call),
    ``total_timesteps`` (the absolute step count of the current learn() call),
    ``start_timesteps`` (the model's step count when it started), ``stats`` (the
    last update's dict) and ``parent`` (the callback that holds this one, when
    one does: SB3's hook for event callbacks; None here).

    SB3's ``_on_step`` is abstract; ``_on_update`` returns True here so that a
    callback that only acts at the end needs no empty method.
    """

    def __init__(self, verbose=0):
        self.verbose = verbose
        self.model = None
        self.n_calls = 0
        self.num_timesteps = 0
        self.total_timesteps = None
        self.start_timesteps = 0
        self.stats = {}
        self.parent = None

    def init_callback(self, model):
        """Called by learn() first: keep the model, then :meth:`_init_callback`."""
        self.model = model
        self._init_callback()

    def on_training_start(self, total_timesteps):
        """Called by learn() before its first batch with the absolute step count it
        trains to (the model's num_timesteps + learn()'s total_timesteps)."""
        self.total_timesteps = int(total_timesteps)
        self.start_timesteps = self.num_timesteps = int(self.model.num_timesteps)
        self._on_training_start()

    def on_rollout_start(self):
        """Called by learn() before each batch is collected."""
        self._on_rollout_start()

    def on_rollout_end(self, batch_steps) -> bool:
        """Called by learn() when a batch of ``batch_steps`` env steps is collected (the
        model's num_timesteps counts them), before its update; False stops training
        without that update. (SB3's per-step callbacks are replayed here:
        :class:`SB3Callback`.)"""
        return bool(self._on_rollout_end(batch_steps))

    def on_update(self, stats) -> bool:
        """Called by learn() after every update; False stops training."""
        self.n_calls += 1
        self.num_timesteps = int(self.model.num_timesteps)
        self.stats = stats
        return bool(self._on_update())

    def on_training_end(self):
        """Called by learn() in its ``finally``: after the last update, a stop, an
        error or Ctrl-C."""
        self._on_training_end()

    def _init_callback(self):
        pass

    def _on_training_start(self):
        pass

    def _on_rollout_start(self):
        pass

    def _on_rollout_end(self, batch_steps) -> bool:
        return True

    def _on_update(self) -> bool:
        return True

    def _on_training_end(self):
        pass


class CallbackList(BaseCallback):
    """Several callbacks called in order. Every one sees every update, even after an
    earlier one asked to stop (as in SB3); training stops if any asks to."""

    def __init__(self, callbacks):
        super().__init__()
        self.callbacks = list(callbacks)

    def _init_callback(self):
        for c in self.callbacks:
            c.init_callback(self.model)

    def _on_training_start(self):
        for c in self.callbacks:
            c.on_training_start(self.total_timesteps)

    def _on_rollout_start(self):
        for c in self.callbacks:
            c.on_rollout_start()

    def _on_rollout_end(self, batch_steps):
        go_on = True
        for c in self.callbacks:
            go_on = c.on_rollout_end(batch_steps) and go_on
        return go_on

    def _on_update(self):
        go_on = True
        for c in self.callbacks:
            go_on = c.on_update(self.stats) and go_on
        return go_on

    def _on_training_end(self):
        # Every callback gets its end (files closed, bar finished), even if one fails.
        error = None
        for c in self.callbacks:
            try:
                c.on_training_end()
            except BaseException as e:  # noqa: BLE001 - re-raised below
                error = error or e
        if error is not None:
            raise error


class FunctionCallback(BaseCallback):
    """A plain ``fn(model, stats)``, called after every update; it stops training by
    returning False (None, or anything else, continues)."""

    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def _on_update(self):
        return self.fn(self.model, self.stats) is not False


# ------------------------------------------------------ Stable-Baselines3's
def is_sb3_callback(obj):
    """Whether ``obj`` is a Stable-Baselines3 callback (SB3 already imported)."""
    mod = sys.modules.get("stable_baselines3.common.callbacks")
    return mod is not None and isinstance(obj, mod.BaseCallback)


class SB3Callback(BaseCallback):
    """An SB3 callback driven by HDPG's learn() loop.

    SB3 calls a callback's ``on_step`` after every env step (every step of all the
    envs at once, for a vector env) while it collects a rollout, and
    ``on_rollout_start`` / ``on_rollout_end`` around it. HDPG collects a batch in
    one loop with no Python call per step to spare (hdpg/collect.py), so
    :class:`SB3Callback` replays a batch's steps when it is complete, before its
    update: ``on_step`` is called once per step of the batch, with the model's
    ``num_timesteps`` advanced step by step as SB3 would have it, then
    ``on_rollout_end``. An SB3 callback therefore sees what it would see in SB3
    (the policy that collected the batch, the step counts it expects), except that
    an ``on_step`` returning False stops training at the end of that batch, which
    is then not trained on, rather than in the middle of it.

    Works with SB3's ``CheckpointCallback``, ``EvalCallback`` (and its
    ``StopTrainingOnRewardThreshold``), ``CallbackList``, ``EveryNTimesteps`` and a
    user's ``BaseCallback`` subclass; SB3 is not imported unless one is passed.
    ``self.callback.locals`` holds at each step what SB3's
    ``OnPolicyAlgorithm.collect_rollouts`` puts there (:func:`rollout_locals`).
    """

    def __init__(self, callback):
        super().__init__()
        self.callback = callback

    def _init_callback(self):
        self.callback.init_callback(self.model)

    def _on_training_start(self):
        self.callback.on_training_start({"total_timesteps": self.total_timesteps}, {})

    def _on_rollout_start(self):
        self.callback.on_rollout_start()

    def _on_rollout_end(self, batch_steps):
        model, K = self.model, self.model.num_envs
        end = model.num_timesteps
        start = end - batch_steps
        go_on = True
        buf, finished = model._last_batch
        steps = rollout_locals(model, buf, finished, self.callback)
        try:
            for t in range(-(-batch_steps // K)):
                model.num_timesteps = min(start + (t + 1) * K, end)
                self.callback.update_locals(dict(next(steps), total_timesteps=self.total_timesteps,
                                                 batch_steps=batch_steps, step=t))
                if not self.callback.on_step():
                    go_on = False
                    break
        finally:
            model.num_timesteps = end
        self.callback.on_rollout_end()
        return go_on

    def _on_training_end(self):
        self.callback.on_training_end()


def rollout_locals(model, buf, finished, callback):
    """Step by step, the locals SB3's ``OnPolicyAlgorithm.collect_rollouts`` hands its
    callback at that step of the batch ``buf`` (K envs), as a VecEnv gives them:
    ``new_obs`` (K x n, raw: after an episode's end the reset observation),
    ``rewards`` (K, float32), ``dones`` (K, bool: terminated or truncated), ``infos``
    (K dicts; at an episode's end ``"episode": {"r", "l"}`` as a Monitor's, and
    ``"TimeLimit.truncated"``), ``actions`` (the sampled actions), ``clipped_actions``
    (those sent to the env), ``values``, ``log_probs``, ``n_steps`` (steps so far in the
    batch), ``n_rollout_steps``, ``env``, ``callback`` and ``self`` (the model).

    Two of SB3's cannot be given: ``infos`` have no ``"terminal_observation"`` (the
    collectors keep the final observation only to bootstrap a truncation), and
    ``new_obs`` of the batch's last step is None with worker processes (the workers
    hold it). ``obs_tensor`` and ``rollout_buffer`` are SB3's own types: not given."""
    import numpy as np
    T, K = buf.T, buf.K
    dones = buf.terminated | buf.truncated
    episodes = iter(finished)  # in step order, env order within a step
    last = model.collector.obs
    last = np.asarray(last, np.float64).reshape(K, -1) if isinstance(last, np.ndarray) else None
    env = model.get_env()
    for t in range(T):
        rows = slice(t * K, (t + 1) * K)
        infos = [{} for _ in range(K)]
        for k in np.flatnonzero(dones[t]):
            infos[k]["episode"] = dict(next(episodes))
            infos[k]["TimeLimit.truncated"] = bool(buf.truncated[t, k])
        actions = buf.actions[rows].copy()
        yield {
            "self": model, "env": env, "callback": callback, "n_rollout_steps": T,
            "n_steps": t + 1,
            "new_obs": buf.raw_obs[(t + 1) * K:(t + 2) * K].copy() if t + 1 < T else last,
            "rewards": buf.rewards[t].astype(np.float32), "dones": dones[t].copy(),
            "infos": infos, "actions": actions,
            "clipped_actions": np.clip(actions, model.act_low, model.act_high).astype(
                actions.dtype),
            "values": buf.values[rows].copy(), "log_probs": buf.logp[rows].copy(),
        }

