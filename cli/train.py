"""``hdpg train``: train HDPG on a gymnasium env, with checkpoints and resume.

The run folder's logic (resume, progress.csv, config.json, curve.png) is
:class:`hdpg.runfolder.RunFolder`; this module turns options into it and its
failures into one-line errors.
"""
import os
import sys

import click

from hdpg.callbacks import DEFAULT_EVAL_EPISODES, DEFAULT_EVAL_EVERY

from ._options import (SectionedCommand, build_config, config_options, config_overrides,
                       env_options, hyperparams_option, make_env_or_fail, resolve_hyperparams,
                       seed_option)


def _write_curve(run, say_why=True):
    """curve.png; without matplotlib, one note (``say_why``: once per run folder, at the
    end of the command that created it, not at every resume)."""
    if not run.write_curve() and say_why:
        click.echo("note: curve.png not written (matplotlib missing; pip install 'hdpg[plot]')",
                   err=True)


@click.command("train", cls=SectionedCommand)
@click.option("--env", "env_id", required=True, help="gymnasium env id with Box spaces, "
              "e.g. Walker2d-v4, or module:EnvId for an env a module of yours registers "
              "(docs/custom-envs.md).")
@env_options
@click.option("--steps", "-n", "--n-timesteps", "steps", type=click.IntRange(min=1),
              default=1_000_000, show_default=True,
              help="Total env steps to train to (over all envs); -n and --n-timesteps are "
                   "rl-zoo3's names.")
@seed_option
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Run folder [default: runs/ENV-dD-sS].")
@click.option("--num-envs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Parallel envs: one worker process each, running the act path itself "
                   "and exchanging with the trainer once per batch.")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its model.npz "
              "to --steps, appending to progress.csv.")
@click.option("--checkpoint-every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Write model.npz every U updates (and always at the end).")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="Threads of the C kernels (OpenMP). 1 is fastest here: the per-step "
                   "kernels are too small to split, and use --num-envs for more cores.")
@click.option("--eval-every", type=click.IntRange(min=0), default=DEFAULT_EVAL_EVERY,
              show_default=True,
              help="Evaluate the deterministic policy after the first update at or past every "
                   "multiple of this many env steps, and at the end; 0: never. Results go to "
                   "progress.csv (eval_return, eval_std, eval_falls, eval_length), the best "
                   "model to best_model.npz.")
@click.option("--eval-episodes", type=click.IntRange(min=1), default=DEFAULT_EVAL_EPISODES,
              show_default=True,
              help="Episodes per evaluation, reset with seeds 0..K-1 (the episodes `hdpg eval "
                   "--episodes K` plays).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--tensorboard-log", "-tb", "tensorboard_log", type=click.Path(file_okay=False),
              default=None,
              help="Write each update's figures as TensorBoard scalars (SB3's tags) to "
                   "DIR/HDPG_k; a resumed run continues the last k. Needs a writer: pip "
                   "install 'hdpg[tensorboard]'.")
@hyperparams_option
@config_options
def train(env_id, env_kwargs, gym_packages, steps, seed, out, num_envs, resume,
          checkpoint_every, threads, eval_every, eval_episodes, quiet, tensorboard_log, preset,
          hyperparams, **kwargs):
    """Train HDPG on ENV and write a run folder.

    The folder gets model.npz (atomically, every --checkpoint-every updates and at
    the end), progress.csv (one row per update), config.json, curve.png and, with
    evaluation on (--eval-every, by default every 100000 steps), best_model.npz.
    Ctrl-C writes a checkpoint and prints how to resume.

    \b
    Examples:
      hdpg train --env Walker2d-v4 --dim 1500
      hdpg train --env HalfCheetah-v4 --steps 300000 --seed 1 --out runs/hc1
      hdpg train --env HalfCheetah-v4 --steps 1000000 --out runs/hc1 --resume
      hdpg train --env Walker2d-v4 --preset paper --num-envs 2
      hdpg train --env Hopper-v4 --eval-every 50000 --eval-episodes 10
      hdpg train --env HalfCheetah-v4 --eval-every 0     # no evaluation
      hdpg train --env my_envs:Reach-v0 --env-kwargs target:0.5   # an env of yours
      hdpg train --env Hopper-v4 --hyperparams best.toml    # a file of hdpg tune --out
      hdpg train --env Hopper-v4 --hyperparams lr:3e-4 --hyperparams epochs:5
    """
    from_files, hyperparams_record = resolve_hyperparams(hyperparams, env_id)
    overrides = {**from_files, **config_overrides(kwargs)}
    for r in hyperparams_record:
        source = f"{r['file']} [{r['table']}]" if "file" in r else r["item"]
        click.echo(f"{env_id}: --hyperparams {source}: {_options_text(r['values'])}", err=True)
    cfg = build_config(preset, overrides, env_id)
    dim = cfg.dim_for(env_id)
    name = env_id.rpartition(":")[2]  # without the module of "module:EnvId"
    out = out or os.path.join("runs", f"{name}-d{dim}-s{seed}")
    from hdpg.runfolder import RunFolder
    run = RunFolder(out)
    if resume and not run.has_checkpoint():
        raise click.BadParameter(f"no checkpoint at {run.model_path} to resume",
                                 param_hint="--resume")
    if not resume and run.exists():
        raise click.ClickException(f"run folder {out} exists; pass --resume to continue it, "
                                   f"or choose another --out")
    if tensorboard_log:
        from hdpg.sb3api import summary_writer_class
        try:
            summary_writer_class()
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--tensorboard-log") from None
    if resume and not env_kwargs:
        env_kwargs = run.env_kwargs()  # the run's env, as it was started
    env = make_env_or_fail(env_id, num_envs, env_kwargs)  # checks the id and the spaces first

    from hdpg import kernels
    kernels.set_num_threads(threads)
    created = False  # a folder this command made: removed if it fails before a checkpoint
    try:
        if resume:
            model = _resume(run, env, env_id, cfg, overrides)
            if model.num_timesteps >= steps:
                click.echo(f"{out} is already trained to {model.num_timesteps} steps "
                           f"(--steps {steps}); nothing to do", err=True)
                return
        else:
            model = _start(run, env, env_id, cfg, dim, seed, preset, overrides)
            created = True
        model.env_kwargs = env_kwargs  # the env's own: evaluation and resume make the same
        model.tensorboard_log = tensorboard_log
        run.write_config(model, steps, preset=preset, num_envs=num_envs, command=sys.argv,
                         eval={"every": eval_every, "episodes": eval_episodes, "seed": 0},
                         env_kwargs=env_kwargs, gym_packages=gym_packages,
                         hyperparams=_applied(preset, env_id, overrides, hyperparams_record))
        resume_cmd = (f"hdpg train --env {env_id} --steps {steps} --out {out} --resume"
                      + (f" --num-envs {num_envs}" if num_envs > 1 else ""))
        _train(run, model, steps, resume_cmd, checkpoint_every=checkpoint_every,
               progress_bar=not quiet, eval_every=eval_every, eval_episodes=eval_episodes)
        _write_curve(run, say_why=not resume)
        click.echo(f"trained {env_id} to {model.num_timesteps} steps: mean return (last 100 "
                   f"episodes) {model.mean_return_100:.1f}; model in {run.model_path}"
                   + _best_text(run), err=True)
    except KeyboardInterrupt:  # before training started: nothing to save
        click.echo("\ninterrupted before training started; nothing written", err=True)
        sys.exit(130)
    finally:
        if created and not run.has_checkpoint():
            # config.json and progress.csv without a model could be neither resumed nor
            # started again ("exists"): the folder goes, as if never made
            run.remove()
        try:
            env.close()  # the env this command made (the model does not own it)
        except Exception:  # vector env workers already gone (SIGINT reaches them too)
            pass


def _train(run, model, steps, resume_cmd, **options):
    """run.train, with Ctrl-C (a checkpoint, then the resume command), a second Ctrl-C
    (no checkpoint) and a bad observation each said in one line."""
    from hdpg.errors import ForcedStop, ObservationError
    try:
        run.train(model, steps, **options)
    except ForcedStop:
        click.echo(f"\nstopped by a second interrupt, without a new checkpoint; the last "
                   f"one is {run.model_path} (if any)\nresume with: {resume_cmd}", err=True)
        sys.exit(130)
    except KeyboardInterrupt:  # run.train saved the checkpoint
        _write_curve(run, say_why=False)
        click.echo(f"\ninterrupted: checkpoint at {model.num_timesteps} steps saved to "
                   f"{run.model_path}\nresume with: {resume_cmd}", err=True)
        sys.exit(130)
    except ObservationError as e:
        last = (f"; the last checkpoint is {run.model_path}" if run.has_checkpoint()
                else "; no checkpoint was written")
        raise click.ClickException(f"{e}{last}") from None


def _best_text(run):
    """'; best eval ...' for the final line, or '' when no evaluation ran."""
    best = run.best_eval()
    if best is None:
        return ""
    falls = best.get("eval_falls")
    return (f"; best deterministic eval return {best['eval_return']:.1f} at "
            f"{best['env_steps']} steps" + (f" ({falls} fell)" if falls else "")
            + f", in {run.best_model_path} (what eval, predict and export take for "
            f"the folder)")


def _resume(run, env, env_id, cfg, overrides):
    """The run's checkpoint on ``env``, with the explicitly given options applied."""
    from hdpg.errors import EnvError, ModelFormatError
    try:
        model = run.load(overrides={k: v for k, v in overrides.items() if k != "dim"})
    except (ModelFormatError, FileNotFoundError) as e:
        raise click.ClickException(f"cannot resume: {e}") from None
    except ValueError as e:  # an explicit option that does not fit the stored config
        raise click.ClickException(str(e)) from None
    if model.env_id != env_id:
        raise click.BadParameter(f"the run in {run.path} trains {model.env_id}, not {env_id}",
                                 param_hint="--env")
    if cfg.dim is not None and cfg.dim != model.dim:
        raise click.BadParameter(f"the run in {run.path} has D={model.dim}; D cannot change",
                                 param_hint="--dim")
    try:
        model.set_env(env)
    except (EnvError, ValueError) as e:  # ValueError: e.g. obs_norm_every with workers
        raise click.ClickException(str(e)) from None
    return model


def _per_env(preset, env_id, overrides):
    """The per-env defaults that apply (those the options given do not override)."""
    from hdpg.config import env_defaults
    if preset != "default":
        return {}
    return {k: v for k, v in env_defaults(env_id)[1].items() if k not in overrides}


def _applied(preset, env_id, overrides, record):
    """config.json's account of where the hyperparameters that differ from the preset came
    from: the shipped per-env defaults applied, and each --hyperparams file or item."""
    from hdpg.config import env_defaults
    table = env_defaults(env_id)[0] if preset == "default" else None
    return {"per_env_defaults": {"table": table,
                                 "values": _per_env(preset, env_id, overrides)},
            "given": record}


def _options_text(values):
    return ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in values.items())


def _start(run, env, env_id, cfg, dim, seed, preset, overrides):
    """A new model in a new run folder, saying which defaults were chosen for the env."""
    from hdpg.agent import HDPG
    from hdpg.errors import EnvError
    if cfg.dim is None:
        click.echo(f"{env_id}: D = {dim} (the default for this env; --dim to change)", err=True)
    per_env = _per_env(preset, env_id, overrides)
    if per_env:
        click.echo(f"{env_id}: per-env defaults {_options_text(per_env)} (hdpg/hyperparams.toml; "
                   f"docs/algorithm.md)", err=True)
    try:
        model = HDPG(env, config=cfg, seed=seed)  # before the folder: a refusal leaves none
    except (EnvError, ValueError) as e:  # e.g. obs_norm_every with worker processes
        raise click.ClickException(str(e)) from None
    model.env_id = env_id
    try:
        run.create()
    except OSError as e:  # a parent that is not a folder, a read-only place, /proc...
        raise click.ClickException(f"cannot create the run folder {run.path}: "
                                   f"{e.strerror or e}") from None
    return model
