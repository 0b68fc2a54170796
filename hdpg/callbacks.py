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
None included, stops. A plain function ``fn(model, stats)`` (the callbacks of
hdpg before this module) is wrapped in :class:`FunctionCallback`, which keeps
their rule: only ``False`` stops, ``None`` continues.

Here: :class:`CallbackList`, :class:`FunctionCallback`,
:class:`ProgressBarCallback` (click's progress bar), :class:`CSVLogger` (the one
progress-CSV schema, :data:`PROGRESS_COLUMNS`, of ``hdpg train`` and
``hdpg sweep``), :class:`CheckpointCallback` and :class:`EvalCallback`
(deterministic evaluation during training, best_model.npz).

Callbacks share the update's ``stats`` dict: what one adds (EvalCallback's
``eval_*`` entries), the ones after it see. So that the evaluation lands in the
update's progress.csv row, :func:`make_callback` puts the EvalCallbacks of a
list first (before the progress bar and CSVLogger); a :class:`CallbackList` you
build yourself runs in your order.
"""
import contextlib
import csv
import math
import os
import sys
import time

# One row per update. ``hdpg train``'s progress.csv and ``hdpg sweep``'s trial
# curves both use it; env_steps comes first (a resumed run trims by it).
PROGRESS_COLUMNS = [
    "env_steps",           # env steps so far (over all envs), absolute
    "wall_s",              # training wall clock so far, continued across resumes
    "mean_return_100",     # mean return of the last (up to) 100 episodes
    "episodes",            # episodes finished so far
    "sigma",               # mean policy σ after the update
    "updates",             # updates so far
    "steps_per_s",         # env steps per second of this learn() call so far
    "explained_variance",  # of the critic on the batch's returns
    "approx_kl",           # actor's approximate KL of the last epoch
    "clip_frac",           # fraction of clipped ratios
    "epochs",              # actor epochs run (fewer when target_kl stops them)
    "batch_steps",         # env steps in this update's batch (the last one may be short)
    "actor_s",             # seconds of the actor's update
    "critic_s",            # seconds of the critic's update (in its own thread)
    "update_s",            # seconds of the whole update
    # EvalCallback's, empty in the rows of updates without an evaluation:
    "eval_return",         # mean return of the deterministic evaluation episodes
    "eval_std",            # their standard deviation (ddof 0)
    "eval_falls",          # how many of them ended early (terminated, not the time limit)
    "eval_length",         # their mean length in env steps
    "eval_s",              # seconds the evaluation took (included in wall_s and steps_per_s)
]
_INT_COLUMNS = {"env_steps", "episodes", "updates", "epochs", "batch_steps", "eval_falls"}
EVAL_COLUMNS = [c for c in PROGRESS_COLUMNS if c.startswith("eval_")]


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


# ------------------------------------------------------------- progress bar
def _hms(seconds):
    if not math.isfinite(seconds):
        return "--:--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class ProgressBarCallback(BaseCallback):
    """Progress on ``stream`` (stderr by default), with absolute step counts (a run
    resumed at 321000 of 1000000 shows 321000/1000000), elapsed time and ETA of
    this learn() call, steps/s, the mean return, σ and, once an
    :class:`EvalCallback` before it has run, the last evaluation's mean return and
    its falls.

    On a terminal it is click's progress bar, redrawn after every update, its status
    shortened to fit the terminal's width (:meth:`short_text`; a line that wraps
    prints a new row at every redraw). Elsewhere (a CI log, a file) it writes a plain
    line when another 10% of this call's steps are done or a minute has passed since
    the last line, whichever comes first, and a last line at the end. A call that
    starts part-way (a resumed run) first says where.
    """

    BAR_WIDTH = 10
    # click's line around the status: "  [bar]  pos/total  pct%  "
    BAR_FIXED = 2 + 1 + BAR_WIDTH + 1 + 2 + 2 + 4 + 2

    EVERY_FRACTION = 0.1
    EVERY_SECONDS = 60.0

    def __init__(self, stream=None):
        super().__init__()
        self.stream = stream
        self._bar = None
        self._eval = None  # (mean return, falls) of the last evaluation seen

    def _on_training_start(self):
        self._out = self.stream if self.stream is not None else sys.stderr
        self._t0 = self._last_t = time.perf_counter()
        self._last_steps = self.start_timesteps
        self._written = True  # nothing new to write yet
        if self.start_timesteps:
            self._out.write(f"resuming at {self.start_timesteps} of {self.total_timesteps} "
                            f"steps\n")
        if getattr(self._out, "isatty", lambda: False)():
            import click
            # The ETA is ours (of this call's rate): click's divides this call's time
            # by the absolute position, which is wrong for a resumed run.
            self._stack = contextlib.ExitStack()
            bar = click.progressbar(
                length=self.total_timesteps, file=self._out, width=self.BAR_WIDTH,
                show_pos=True, show_percent=True, show_eta=False,
                item_show_func=lambda text: text)
            bar.pos = self.start_timesteps  # drawn from there, not from 0
            self._bar = self._stack.enter_context(bar)

    def _timing(self):
        """(elapsed s, steps/s, ETA s) of this learn() call so far."""
        elapsed = time.perf_counter() - self._t0
        done = self.num_timesteps - self.start_timesteps
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total_timesteps - self.num_timesteps) / rate if rate > 0 else math.inf
        return elapsed, rate, eta

    def text(self):
        """The status after the last update (without the bar and the position)."""
        elapsed, rate, eta = self._timing()
        s = self.stats
        episodes = int(s.get("episodes") or 0)
        if episodes:
            ret = (f"mean return (last {min(episodes, 100)} episodes) "
                   f"{s.get('mean_return_100', math.nan):.1f}")
        else:
            ret = "no episode finished yet"
        text = (f"elapsed {_hms(elapsed)}, ETA {_hms(eta)}  {rate:.0f} steps/s  {ret}  "
                f"sigma {s.get('sigma', math.nan):.3f}")
        if self._eval is not None:
            text += f"  eval {self._eval[0]:.1f}" + (f", {self._eval[1]} fell" if self._eval[1]
                                                     else "")
        return text

    def short_text(self, columns):
        """The status in at most ``columns`` characters: the mean return, the last
        evaluation, σ, the ETA and the speed, the last ones left out first."""
        _, rate, eta = self._timing()
        s = self.stats
        parts = [f"ret {s.get('mean_return_100', math.nan):.1f}"
                 if s.get("episodes") else "no episode yet"]
        if self._eval is not None:
            parts.append(f"eval {self._eval[0]:.1f}" + (f" {self._eval[1]} fell"
                                                        if self._eval[1] else ""))
        parts += [f"σ {s.get('sigma', math.nan):.3f}", f"ETA {_hms(eta)}",
                  f"{rate:.0f} steps/s"]
        while len(parts) > 1 and len("  ".join(parts)) > columns:
            parts.pop()
        return "  ".join(parts)[:max(columns, 0)]

    def line(self):
        """The plain line written where there is no terminal."""
        pct = 100 * self.num_timesteps // max(1, self.total_timesteps)  # floor, as click
        return f"{self.num_timesteps}/{self.total_timesteps} ({pct}%)  {self.text()}"

    def _on_update(self):
        if self.stats.get("eval_return") is not None:
            self._eval = (self.stats["eval_return"], self.stats.get("eval_falls"))
        if self._bar is not None:
            import shutil
            digits = 2 * len(str(self.total_timesteps)) + 1  # "pos/total"
            columns = shutil.get_terminal_size((80, 24)).columns - self.BAR_FIXED - digits - 1
            self._bar.update(self.num_timesteps - self._last_steps, self.short_text(columns))
            self._last_steps = self.num_timesteps
            return True
        now = time.perf_counter()
        step = self.EVERY_FRACTION * (self.total_timesteps - self.start_timesteps)
        if (self.num_timesteps >= self.total_timesteps or now - self._last_t >= self.EVERY_SECONDS
                or self.num_timesteps - self._last_steps >= step):
            self._write()
        else:
            self._written = False
        return True

    def _write(self):
        self._out.write(self.line() + "\n")
        self._out.flush()
        self._last_t, self._last_steps = time.perf_counter(), self.num_timesteps
        self._written = True

    def _on_training_end(self):
        if self._bar is not None:
            self._stack.close()  # click ends the bar's line
            self._bar = None
        elif self.n_calls and not self._written:
            self._write()  # where a stopped or interrupted run ended


# --------------------------------------------------------------- CSV log
def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return v


def _parse(name, text):
    if text == "" or text is None:
        return None
    if name in _INT_COLUMNS:
        try:
            return int(text)
        except ValueError:
            return float(text)
    return float(text)


def read_progress(path):
    """The rows of a progress CSV as dicts of numbers (None where a cell is empty)."""
    with open(path, newline="") as f:
        return [{k: _parse(k, v) for k, v in row.items() if k is not None}
                for row in csv.DictReader(f)]


def last_wall_s(path):
    """wall_s of the last row of a progress CSV (0 when there is none)."""
    try:
        rows = read_progress(path)
        return float(rows[-1]["wall_s"]) if rows else 0.0
    except (OSError, KeyError, ValueError, TypeError):
        return 0.0


def read_header(path):
    """The column names of a CSV file (None when it is missing or empty)."""
    try:
        with open(path, newline="") as f:
            return next(csv.reader(f), None)
    except FileNotFoundError:
        return None


class CSVLogger(BaseCallback):
    """One :data:`PROGRESS_COLUMNS` row per update, written to ``path`` and flushed.

    ``append`` continues an existing file (whose header must be
    PROGRESS_COLUMNS; :func:`hdpg.runfolder.trim_progress` brings an older one to
    it) and its wall clock; otherwise the first training replaces the file. A
    later learn() with the same logger appends. progress.csv is an append-only
    log, the one file not written through :mod:`hdpg.fileio`: a kill can leave a
    torn last row, which a resumed run drops.

    ``path=None`` writes no file; ``keep_rows`` keeps every row in ``rows`` (the
    sweep summarises them). ``last_row`` is the latest row.
    """

    def __init__(self, path, append=False, keep_rows=False):
        super().__init__()
        self.path = os.fspath(path) if path is not None else None
        self.append = append
        self.rows = [] if keep_rows else None
        self.last_row = None
        self._file = self._writer = None
        self._wall0 = 0.0

    def _on_training_start(self):
        self._t0 = time.perf_counter()
        self._prev_steps = self.start_timesteps
        if self.last_row is not None:  # a later learn() with this logger
            self._wall0 = self.last_row["wall_s"]
        if self.path is None:
            return
        header = read_header(self.path)
        continuing = bool(header) and (self.append or self.last_row is not None)
        if continuing and header != PROGRESS_COLUMNS:
            raise ValueError(f"{self.path} has the columns {','.join(header)}, not "
                             f"{','.join(PROGRESS_COLUMNS)}")
        if continuing and self.last_row is None:
            self._wall0 = last_wall_s(self.path)
        self._file = open(self.path, "a" if continuing else "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=PROGRESS_COLUMNS)
        if not continuing:
            self._writer.writeheader()
            self._file.flush()

    def _on_update(self):
        row = {k: self.stats.get(k) for k in PROGRESS_COLUMNS}
        row.update(env_steps=self.num_timesteps, batch_steps=self.num_timesteps - self._prev_steps,
                   wall_s=self._wall0 + time.perf_counter() - self._t0)
        self._prev_steps = self.num_timesteps
        self.last_row = row
        if self.rows is not None:
            self.rows.append(row)
        if self._writer is not None:
            self._writer.writerow({k: _fmt(v) for k, v in row.items()})
            self._file.flush()
        return True

    def _on_training_end(self):
        if self._file is not None:
            self._file.close()
            self._file = self._writer = None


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
