"""Callbacks of :meth:`HDPG.learn`, after Stable-Baselines3's ``common/callbacks.py``.

A callback is called once per *update* (one batch of ``update_every`` env steps),
not per env step as in SB3: a Python call per step would cost in the collection
loop, and nothing in HDPG changes between two updates. ``learn()`` turns its
``callback`` argument into one :class:`BaseCallback` with :func:`make_callback`
and then calls, in this order::

    callback.init_callback(model)
    callback.on_training_start(target)     # target: the absolute step count trained to
    try:
        ... after every update:
            if not callback.on_update(stats):   # stats: learn()'s dict of the update
                break
    finally:
        callback.on_training_end()         # also after an error or Ctrl-C

``on_update`` returning False stops training after that update. As in SB3,
:meth:`BaseCallback._on_update` must return True to continue: any false value,
None included, stops. A plain function ``fn(model, stats)`` is wrapped in
:class:`FunctionCallback`, whose rule is looser: only ``False`` stops, ``None``
continues.

Here: :class:`CallbackList`, :class:`FunctionCallback`,
:class:`ProgressBarCallback` (:mod:`hdpg.progressbar`), :class:`CSVLogger` (progress.csv
in the format of :mod:`hdpg.runformat`), :class:`CheckpointCallback` and :class:`EvalCallback`
(deterministic evaluation during training, best_model.npz).

Callbacks share the update's ``stats`` dict: what one adds (EvalCallback's
``eval_*`` entries), the ones after it see. So that the evaluation lands in the
update's progress.csv row, :func:`make_callback` puts the EvalCallbacks of a
list first (before the progress bar and CSVLogger); a :class:`CallbackList` you
build yourself runs in your order.
"""
import math
import os
import sys
import time

from .basecallback import (BaseCallback, CallbackList, FunctionCallback,  # noqa: F401
                           SB3Callback, is_sb3_callback, rollout_locals)
from .progressbar import ProgressBarCallback
from .runformat import (EVAL_COLUMNS, PROGRESS_COLUMNS, ProgressWriter,  # noqa: F401
                        last_wall_s, read_header, read_progress)


def make_callback(callback=None, progress_bar=False):
    """One BaseCallback from what ``learn(callback=...)`` accepts: None, a
    BaseCallback, one of Stable-Baselines3's callbacks (SB3Callback), a function
    ``fn(model, stats)``, or a list of these. In a list
    the :class:`EvalCallback` s go first (their stats then reach the others, see
    the module docstring); with ``progress_bar`` a :class:`ProgressBarCallback`
    comes next, before the rest."""
    if callback is None:
        items = []
    elif is_sb3_callback(callback):
        items = [SB3Callback(callback)]
    elif isinstance(callback, BaseCallback):
        items = [callback]
    elif isinstance(callback, (list, tuple)):
        items = [make_callback(c) for c in callback]
    elif callable(callback):
        items = [FunctionCallback(callback)]
    else:
        raise TypeError(f"callback must be a BaseCallback, a function (model, stats) or a "
                        f"list of these, not {type(callback).__name__}")
    if len(items) == 1 and not progress_bar and not isinstance(callback, (list, tuple)):
        return items[0]
    evals = [c for c in items if isinstance(c, EvalCallback)]
    rest = [c for c in items if not isinstance(c, EvalCallback)]
    return CallbackList(evals + ([ProgressBarCallback()] if progress_bar else []) + rest)



# --------------------------------------------------------------- CSV log
class CSVLogger(BaseCallback):
    """One :data:`PROGRESS_COLUMNS` row per update, written to ``path`` and flushed.

    ``append`` continues an existing file (whose header must be
    PROGRESS_COLUMNS; :func:`hdpg.runfolder.trim_progress` brings an older one to
    it) and its wall clock; otherwise the first training replaces the file. A
    later learn() with the same logger appends. The rows are written by
    :class:`hdpg.runformat.ProgressWriter`.

    ``path=None`` writes no file; ``keep_rows`` keeps every row in ``rows`` (the
    sweep summarises them). ``last_row`` is the latest row.
    """

    def __init__(self, path, append=False, keep_rows=False):
        super().__init__()
        self.path = os.fspath(path) if path is not None else None
        self.append = append
        self.rows = [] if keep_rows else None
        self.last_row = None
        self._writer = None
        self._wall0 = 0.0

    def _on_training_start(self):
        self._t0 = time.perf_counter()
        self._prev_steps = self.start_timesteps
        if self.last_row is not None:  # a later learn() with this logger
            self._wall0 = self.last_row["wall_s"]
        if self.path is None:
            return
        continuing = bool(read_header(self.path)) and (self.append or self.last_row is not None)
        if continuing and self.last_row is None:
            self._wall0 = last_wall_s(self.path)
        self._writer = ProgressWriter(self.path, continuing)

    def _on_update(self):
        row = {k: self.stats.get(k) for k in PROGRESS_COLUMNS}
        row.update(env_steps=self.num_timesteps, batch_steps=self.num_timesteps - self._prev_steps,
                   wall_s=self._wall0 + time.perf_counter() - self._t0)
        self._prev_steps = self.num_timesteps
        self.last_row = row
        if self.rows is not None:
            self.rows.append(row)
        if self._writer is not None:
            self._writer.write(row)
        return True

    def _on_training_end(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None



class CheckpointCallback(BaseCallback):
    """``model.save(path)`` (atomic) after every ``every_updates``-th update, counted
    in the model's own updates so that a resumed run keeps the same checkpoints."""

    def __init__(self, path, every_updates=1):
        super().__init__()
        if isinstance(every_updates, bool) or int(every_updates) != every_updates \
                or every_updates < 1:
            raise ValueError(f"every_updates={every_updates!r}: must be a positive integer")
        self.path = os.fspath(path)
        self.every_updates = int(every_updates)

    def _on_update(self):
        if self.stats["updates"] % self.every_updates == 0:
            self.model.save(self.path)
        return True


# --------------------------------------------------------------- evaluation
# hdpg train's defaults (--eval-every, --eval-episodes): ten points on a 1M-step
# curve and ~5% more env steps (at most 5 x 1000 steps per 100k); what that costs
# in time is in docs/performance.md.
DEFAULT_EVAL_EVERY = 100_000
DEFAULT_EVAL_EPISODES = 5


class EvalCallback(BaseCallback):
    """Evaluate the model during training, as SB3's ``EvalCallback`` does.

    After the first update at or past every multiple of ``eval_every`` env steps
    (absolute counts, so a resumed run evaluates at the same points; an update
    that passes two multiples evaluates once), and after the update that reaches
    learn()'s target (``eval_at_end``; not after a stop or Ctrl-C), it plays
    ``n_eval_episodes`` episodes on ``eval_env`` with :func:`hdpg.evaluate.evaluate`
    (episode i reset with ``seed + i``, the same episodes every time, as
    ``hdpg eval --seed SEED`` plays them) and adds ``eval_return``, ``eval_std``,
    ``eval_falls``, ``eval_length`` and ``eval_s`` to the update's stats, which
    CSVLogger writes when it runs after this callback (:func:`make_callback`
    sees to that).

    The policy is the deterministic one (the mean action, clipped) in
    ``precision``, by default the model's own training precision
    (``model.policy(model.config.precision)``): an int16 model is judged in int16,
    as ``hdpg eval --precision int16`` would. ``deterministic=False`` plays
    ``model.predict``'s stochastic actions instead (from predict's own generator).
    Evaluating never touches the training env or ``model.rng``: a run with
    evaluation gives the same model as one without, bit for bit.

    When the mean return beats ``best_mean_reward`` (-inf at first; a resumed run
    passes the best so far, :meth:`hdpg.runfolder.RunFolder.best_eval` reads it back
    from progress.csv) the model is saved to ``best_model_path`` (atomically, if
    given) and ``callback_on_new_best`` (a callback or function, told with this
    update's stats) runs; it returning False stops training.

    ``eval_env``: a gymnasium env (left open), an env id, or None for one env of
    the model's env id; the latter two are made at training start and closed at
    training end. Attributes: ``last_result`` (an EvalResult), ``evaluations``
    (``(env_steps, EvalResult)`` of every evaluation of this callback),
    ``best_mean_reward``, ``best_timesteps``.
    """

    def __init__(self, eval_env=None, eval_every=DEFAULT_EVAL_EVERY,
                 n_eval_episodes=DEFAULT_EVAL_EPISODES, seed=0, best_model_path=None,
                 callback_on_new_best=None, deterministic=True, precision=None,
                 eval_at_end=True, best_mean_reward=-math.inf, verbose=0):
        super().__init__(verbose)
        for name, v in (("eval_every", eval_every), ("n_eval_episodes", n_eval_episodes)):
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"{name}={v!r}: must be a positive integer")
        self.eval_env = eval_env
        self.eval_every = int(eval_every)
        self.n_eval_episodes = int(n_eval_episodes)
        self.seed = int(seed)
        self.best_model_path = os.fspath(best_model_path) if best_model_path is not None else None
        self.callback_on_new_best = (make_callback(callback_on_new_best)
                                     if callback_on_new_best is not None else None)
        self.deterministic = bool(deterministic)
        self.precision = precision
        self.eval_at_end = bool(eval_at_end)
        self.best_mean_reward = float(best_mean_reward)
        self.best_timesteps = None
        self.last_result = None
        self.evaluations = []
        self._env = None
        self._owns_env = False

    def _init_callback(self):
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.parent = self
            self.callback_on_new_best.init_callback(self.model)

    def _on_training_start(self):
        if self._env is None:
            self._env, self._owns_env = self._make_env()
        self._done = self.num_timesteps // self.eval_every  # multiples already behind us
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.on_training_start(self.total_timesteps)

    def _make_env(self):
        from .env import make_env
        if self.eval_env is not None and not isinstance(self.eval_env, str):
            return self.eval_env, False
        if self.eval_env is not None:
            return make_env(self.eval_env, 1), True
        if not self.model.env_id:
            raise ValueError("EvalCallback: the model names no env id; pass eval_env")
        return make_env(self.model.env_id, 1, env_kwargs=self.model.env_kwargs), True

    def _on_update(self):
        passed = self.num_timesteps // self.eval_every
        at_end = self.eval_at_end and self.num_timesteps >= self.total_timesteps
        if passed <= self._done and not at_end:
            return True
        self._done = passed
        return self._evaluate()

    def _policy(self):
        model = self.model
        if not self.deterministic:
            return lambda rows: model.predict(rows, deterministic=False)[0]
        return model.policy(self.precision or model.config.precision)

    def _evaluate(self):
        from .evaluate import ObservationError, evaluate
        t0 = time.perf_counter()
        try:
            res = evaluate(self._policy(), self._env, self.n_eval_episodes, self.seed)
        except ObservationError as e:
            raise ObservationError(f"evaluation at {self.num_timesteps} steps, {e}") from None
        self.stats.update(eval_return=res.mean, eval_std=res.std, eval_falls=res.falls,
                          eval_length=res.mean_length, eval_s=time.perf_counter() - t0)
        self.last_result = res
        self.evaluations.append((self.num_timesteps, res))
        if self.verbose:
            print(f"eval at {self.num_timesteps} steps: {res.mean:.1f} ± {res.std:.1f}, "
                  f"{res.falls} of {res.episodes} fell", file=sys.stderr)
        if not res.mean > self.best_mean_reward:
            return True
        self.best_mean_reward, self.best_timesteps = res.mean, self.num_timesteps
        if self.best_model_path is not None:
            self.model.save(self.best_model_path)
        if self.callback_on_new_best is not None:
            return self.callback_on_new_best.on_update(self.stats)
        return True

    def _on_training_end(self):
        try:
            if self.callback_on_new_best is not None:
                self.callback_on_new_best.on_training_end()
        finally:
            if self._owns_env and self._env is not None:
                self._env.close()
            if self._owns_env:
                self._env = None
