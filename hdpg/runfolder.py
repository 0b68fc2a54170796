"""A training run's folder: the layout ``hdpg train`` writes, usable from Python.

Layout::

    model.npz      the model: every ``checkpoint_every`` updates, at the end, on Ctrl-C
    best_model.npz the model of the best deterministic evaluation so far (with eval_every)
    progress.csv   one row per update (hdpg.runformat.PROGRESS_COLUMNS; the eval_*
                   columns filled in the rows of updates that evaluated)
    config.json    what was run: env, steps, seed, D, hyperparameters, command, version
    curve.png      the learning curve and the periodic evaluations, titled with env,
                   D and seed (when matplotlib is installed)

::

    from hdpg import HDPG
    from hdpg.runfolder import RunFolder
    run = RunFolder("runs/hc1")
    model = run.load(env) if run.has_checkpoint() else HDPG(env, seed=0)
    run.create(exist_ok=True)
    run.write_config(model, steps=1_000_000)
    run.train(model, 1_000_000, checkpoint_every=5, progress_bar=True, eval_every=100_000)
    run.write_curve()
    run.best_eval()   # the progress row of the best evaluation (best_model.npz), or None

:meth:`RunFolder.train` resumes where the model is: progress.csv loses the rows
written after the model's checkpoint (a kill between a row and the next
checkpoint, or in the middle of a row), the temporary files of writes that a
kill cut short are removed, and the wall clock continues from the last row.
The best evaluation so far is read back from progress.csv (the highest
``eval_return`` of the rows kept), so a resumed run replaces best_model.npz only
with a better model; best_model.npz is the model of that row.
Every file but the append-only progress.csv is written through
:mod:`hdpg.fileio` (atomically).
"""
import math
import os
import sys

from .callbacks import DEFAULT_EVAL_EPISODES, CheckpointCallback, CSVLogger, EvalCallback
from .fileio import atomic_write, remove_stale_temporaries, write_json
from .runformat import (BEST, CONFIG, CURVE, MODEL, PROGRESS, read_config,  # noqa: F401
                        read_progress, trim_progress)


def curve_series(rows):
    """What a learning curve plots from progress rows: ``(steps, means, eval_steps,
    eval_returns)``, the 100-episode training mean against env steps and the periodic
    deterministic evaluations (the rows with an ``eval_return``)."""
    train = [r for r in rows
             if r.get("env_steps") is not None and r.get("mean_return_100") is not None]
    evals = [r for r in rows if r.get("env_steps") is not None
             and r.get("eval_return") is not None and r["eval_return"] == r["eval_return"]]
    return ([r["env_steps"] for r in train], [r["mean_return_100"] for r in train],
            [r["env_steps"] for r in evals], [r["eval_return"] for r in evals])


def curve_title(config, fallback=""):
    """A curve's title from a run's config.json contents: "env, D = dim, seed s" (the
    parts it records); ``fallback`` when it records none."""
    config = config or {}
    parts = [str(config["env"])] if config.get("env") is not None else []
    if config.get("dim") is not None:
        parts.append(f"D = {config['dim']}")
    if config.get("seed") is not None:
        parts.append(f"seed {config['seed']}")
    return ", ".join(parts) or fallback


def draw_curve(ax, rows, color=None, label=None):
    """Draw :func:`curve_series` of ``rows`` on a matplotlib Axes: the training curve as
    a line and the evaluations as markers of the same colour. With a ``label`` (one run
    among several) the line takes it and the markers stay out of the legend. Returns
    (line, markers)."""
    steps, means, eval_steps, eval_returns = curve_series(rows)
    line, = ax.plot(steps, means, color=color,
                    label=label if label else "training mean (last 100 episodes)")
    markers, = ax.plot(eval_steps, eval_returns, linestyle="none", marker="o",
                       markersize=5, color=line.get_color(),
                       label=f"_{label}: deterministic eval" if label else "deterministic eval")
    ax.set_xlabel("env steps")
    ax.set_ylabel("return")
    ax.grid(alpha=0.3)
    return line, markers


def write_curve(progress_path, png_path, title=""):
    """``png_path`` from a progress CSV, atomically: the training mean (the last 100
    episodes) against env steps and the periodic evaluations as markers
    (:func:`draw_curve`). Returns False, writing nothing, when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    rows = read_progress(progress_path)
    fig, ax = plt.subplots(figsize=(6, 4))
    try:
        draw_curve(ax, rows)
        if curve_series(rows)[2]:
            ax.legend(fontsize="small")
        ax.set_title(title)
        fig.tight_layout()
        with atomic_write(png_path, "wb") as f:
            fig.savefig(f, format="png", dpi=100)
    finally:
        plt.close(fig)
    return True


class RunFolder:
    """The files of one training run in ``path`` (see the module docstring)."""

    def __init__(self, path):
        self.path = os.fspath(path)
        self.model_path = os.path.join(self.path, MODEL)
        self.progress_path = os.path.join(self.path, PROGRESS)
        self.config_path = os.path.join(self.path, CONFIG)
        self.curve_path = os.path.join(self.path, CURVE)
        self.best_model_path = os.path.join(self.path, BEST)

    def __repr__(self):
        return f"RunFolder({self.path!r})"

    def exists(self):
        return os.path.exists(self.path)

    def has_checkpoint(self):
        return os.path.isfile(self.model_path)

    def create(self, exist_ok=False):
        """Make the folder (FileExistsError if it exists, unless ``exist_ok``)."""
        os.makedirs(self.path, exist_ok=exist_ok)

    def remove(self):
        """Delete the folder and what is in it (a run that failed before its first
        checkpoint, in a folder its command made)."""
        import shutil
        shutil.rmtree(self.path, ignore_errors=True)

    def load(self, env=None, num_envs=None, overrides=None):
        """The checkpoint as an HDPG model, with ``overrides`` of its hyperparameters
        (HDPG.load: FileNotFoundError, ModelFormatError, EnvError for an env that does
        not fit, ValueError for an override out of its domain)."""
        from .agent import HDPG
        return HDPG.load(self.model_path, env=env, num_envs=num_envs, **(overrides or {}))

    def write_config(self, model, steps, preset="default", num_envs=None, command=None,
                     **extra):
        """config.json: what this run trains (``num_envs`` defaults to the model's,
        ``command`` to sys.argv; ``extra`` entries are added, e.g. the evaluation's
        settings)."""
        from . import __version__, kernels
        write_json(self.config_path, {**extra,
            "env": model.env_id, "steps": int(steps), "seed": model.seed,
            "num_envs": int(model.num_envs if num_envs is None else num_envs),
            "preset": preset, "dim": model.dim,
            "hyperparameters": model.config.to_dict(),
            "kernel_threads": kernels.get_num_threads(),
            "command": list(sys.argv if command is None else command),
            "hdpg_version": __version__,
        })

    def config(self):
        """config.json's contents, {} when it is missing or unreadable."""
        return read_config(self.config_path)

    def env_kwargs(self):
        """The env's keyword arguments config.json records ({} when it records none)."""
        kwargs = self.config().get("env_kwargs")
        return dict(kwargs) if isinstance(kwargs, dict) else {}

    def prepare_resume(self, num_timesteps):
        """Make the folder agree with a model at ``num_timesteps``: drop the progress
        rows past it and the temporaries of killed writes."""
        trim_progress(self.progress_path, num_timesteps)
        for name in (MODEL, BEST, PROGRESS, CONFIG, CURVE):
            remove_stale_temporaries(self.path, name)

    def best_eval(self):
        """The progress.csv row of the best evaluation (the highest ``eval_return``,
        the first of equals: the model best_model.npz holds); None when no row has
        an evaluation."""
        if not os.path.isfile(self.progress_path):
            return None
        best = None
        for row in read_progress(self.progress_path):
            r = row.get("eval_return")
            if r is not None and r == r and (best is None or r > best["eval_return"]):
                best = row
        return best

    def train(self, model, total_timesteps, checkpoint_every=1, progress_bar=False,
              callback=None, eval_every=0, eval_episodes=DEFAULT_EVAL_EPISODES, eval_seed=0):
        """Train ``model`` up to ``total_timesteps`` env steps in all (absolute, as
        ``hdpg train --steps``; nothing happens when it is there already).

        Appends to progress.csv, saves model.npz every ``checkpoint_every`` updates
        (None: only at the end) and at the end. With ``eval_every`` (env steps; 0
        or None: no evaluation) an :class:`hdpg.callbacks.EvalCallback` plays
        ``eval_episodes`` deterministic episodes (reset with ``eval_seed + i``) on
        an env of the model's id at every multiple and at the end, logs them in
        the same progress row and keeps best_model.npz. ``callback`` (anything
        ``HDPG.learn`` takes) runs after those. Ctrl-C saves a checkpoint and
        re-raises KeyboardInterrupt; a second Ctrl-C (hdpg.agent.ForcedStop)
        re-raises at once without one. Returns the model.
        """
        from .errors import ForcedStop
        if model.num_timesteps >= total_timesteps:
            return model
        self.prepare_resume(model.num_timesteps)
        callbacks = []
        if eval_every:
            best = self.best_eval()
            callbacks.append(EvalCallback(
                None, eval_every, eval_episodes, seed=eval_seed,
                best_model_path=self.best_model_path,
                best_mean_reward=best["eval_return"] if best else -math.inf))
        callbacks.append(CSVLogger(self.progress_path, append=True))
        if checkpoint_every:
            callbacks.append(CheckpointCallback(self.model_path, checkpoint_every))
        if callback is not None:
            callbacks.append(callback)
        try:
            model.learn(total_timesteps - model.num_timesteps, progress_bar=progress_bar,
                        callback=callbacks)
        except ForcedStop:
            raise
        except KeyboardInterrupt:
            model.save(self.model_path)
            raise
        model.save(self.model_path)
        return model

    def curve_title(self):
        """curve.png's title: env, D and seed from config.json (:func:`curve_title`); the
        folder's name when config.json is missing or records none of them."""
        return curve_title(self.config(), fallback=os.path.basename(os.path.abspath(self.path)))

    def write_curve(self):
        """curve.png from progress.csv (the training curve and the evaluations), titled
        :meth:`curve_title`; False when matplotlib is missing."""
        return write_curve(self.progress_path, self.curve_path, title=self.curve_title())
