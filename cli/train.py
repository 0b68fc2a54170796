"""``hdpg train``: train HDPG on a gymnasium env, with checkpoints and resume."""
import csv
import math
import os
import sys
import time

import click

from ._options import build_config, config_options, config_overrides, make_env_or_fail, seed_option

PROGRESS_COLUMNS = ["env_steps", "wall_s", "mean_return_100", "episodes", "sigma", "updates",
                    "steps_per_s", "explained_variance", "approx_kl", "clip_frac", "epochs",
                    "update_s"]


def _last_wall_s(path):
    """wall_s of the last row of an existing progress.csv (0 when none)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        return float(rows[-1]["wall_s"]) if rows else 0.0
    except (OSError, KeyError, ValueError, IndexError):
        return 0.0


def _trim_progress(path, max_steps):
    """Drop rows past the checkpoint (written after it, before a kill), atomically."""
    if not os.path.isfile(path):
        return
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return
    keep = [lines[0]]
    for line in lines[1:]:
        try:
            steps = float(line.split(",", 1)[0])
        except ValueError:
            continue  # a row cut short by a kill
        if steps <= max_steps and line.endswith("\n"):
            keep.append(line)
    if len(keep) != len(lines):
        tmp = path + ".tmp"
        with open(tmp, "w", newline="") as f:
            f.writelines(keep)
        os.replace(tmp, path)


def write_curve(run_dir):
    """curve.png from progress.csv; a one-line note when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        click.echo("note: curve.png not written (matplotlib missing; pip install 'hdpg[plot]')",
                   err=True)
        return
    xs, ys = [], []
    with open(os.path.join(run_dir, "progress.csv"), newline="") as f:
        for row in csv.DictReader(f):
            try:
                xs.append(float(row["env_steps"]))
                ys.append(float(row["mean_return_100"]))
            except (KeyError, ValueError):
                pass
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(xs, ys)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean return (last 100 episodes)")
    ax.set_title(os.path.basename(os.path.abspath(run_dir)))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = os.path.join(run_dir, ".curve.png.tmp")
    fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    os.replace(tmp, os.path.join(run_dir, "curve.png"))


@click.command("train")
@click.option("--env", "env_id", required=True, help="gymnasium env id with Box spaces, "
              "e.g. Walker2d-v4.")
@click.option("--steps", type=click.IntRange(min=1), default=1_000_000, show_default=True,
              help="Total env steps to train to (over all envs).")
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
@click.option("--quiet", is_flag=True, help="No progress bar.")
@config_options
def train(env_id, steps, seed, out, num_envs, resume, checkpoint_every, threads, quiet, preset,
          **kwargs):
    """Train HDPG on ENV and write a run folder.

    The folder gets model.npz (atomically, every --checkpoint-every updates and at
    the end), progress.csv (one row per update), config.json and curve.png.
    Ctrl-C writes a checkpoint and prints how to resume.

    \b
    Examples:
      hdpg train --env Walker2d-v4 --dim 1500
      hdpg train --env HalfCheetah-v4 --steps 300000 --seed 1 --out runs/hc1
      hdpg train --env HalfCheetah-v4 --steps 1000000 --out runs/hc1 --resume
      hdpg train --env Walker2d-v4 --preset paper --num-envs 2
    """
    overrides = config_overrides(kwargs)
    cfg = build_config(preset, overrides, env_id)
    dim = cfg.dim_for(env_id)
    out = out or os.path.join("runs", f"{env_id}-d{dim}-s{seed}")
    model_path = os.path.join(out, "model.npz")
    progress_path = os.path.join(out, "progress.csv")
    config_path = os.path.join(out, "config.json")

    if resume:
        if not os.path.isfile(model_path):
            raise click.BadParameter(f"no checkpoint at {model_path} to resume",
                                     param_hint="--resume")
    elif os.path.exists(out):
        raise click.ClickException(f"run folder {out} exists; pass --resume to continue it, "
                                   f"or choose another --out")

    env = make_env_or_fail(env_id, num_envs)  # checks the id and the spaces first

    from hdpg import kernels
    from hdpg.agent import HDPG, EnvError, ForcedStop, ObservationError
    from hdpg.fileio import write_json
    from hdpg.modelio import ModelFormatError

    kernels.set_num_threads(threads)
    try:
        if resume:
            try:
                model = HDPG.load(model_path)
            except (ModelFormatError, FileNotFoundError) as e:
                raise click.ClickException(f"cannot resume: {e}") from None
            if model.env_id != env_id:
                raise click.BadParameter(f"the run in {out} trains {model.env_id}, not {env_id}",
                                         param_hint="--env")
            if cfg.dim is not None and cfg.dim != model.dim:
                raise click.BadParameter(f"the run in {out} has D={model.dim}; D cannot change",
                                         param_hint="--dim")
            for k, v in overrides.items():  # explicit options change the rest of the run
                if k != "dim":
                    setattr(model.config, k, v)
            try:
                model.config.validate()
                model.set_env(env)
            except (ValueError, EnvError) as e:
                raise click.ClickException(str(e)) from None
            model._owns_env = True
            if model.num_timesteps >= steps:
                click.echo(f"{out} is already trained to {model.num_timesteps} steps "
                           f"(--steps {steps}); nothing to do", err=True)
                return
            _trim_progress(progress_path, model.num_timesteps)
            for name in os.listdir(out):  # temporary files of a save that a kill cut short
                if name.startswith(".tmp-model.npz-"):
                    os.unlink(os.path.join(out, name))
            wall0 = _last_wall_s(progress_path)
        else:
            if cfg.dim is None:
                click.echo(f"{env_id}: D = {dim} (the default for this env; --dim to change)",
                           err=True)
            from hdpg.config import ENV_DEFAULTS, env_family
            per_env = {k: v for k, v in ENV_DEFAULTS.get(env_family(env_id), {}).items()
                       if k not in overrides} if preset == "default" else {}
            if per_env:
                click.echo(f"{env_id}: per-env defaults " + ", ".join(
                    f"--{k.replace('_', '-')} {v}" for k, v in per_env.items())
                    + " (docs/algorithm.md)", err=True)
            os.makedirs(out)
            model = HDPG(env, config=cfg, seed=seed)
            model.env_id = env_id
            model._owns_env = True
            wall0 = 0.0
        write_json(config_path, {
            "env": env_id, "steps": steps, "seed": model.seed, "num_envs": num_envs,
            "preset": preset, "dim": model.dim, "hyperparameters": model.config.to_dict(),
            "kernel_threads": kernels.get_num_threads(), "command": sys.argv,
            "hdpg_version": _version(),
        })
        new_csv = not os.path.isfile(progress_path) or os.path.getsize(progress_path) == 0
        csv_file = open(progress_path, "a", newline="")
        writer = csv.DictWriter(csv_file, fieldnames=PROGRESS_COLUMNS, extrasaction="ignore")
        if new_csv:
            writer.writeheader()
        t0 = time.perf_counter()

        def callback(m, stats):
            row = dict(stats, wall_s=round(wall0 + time.perf_counter() - t0, 3))
            writer.writerow({k: _fmt(row.get(k)) for k in PROGRESS_COLUMNS})
            csv_file.flush()
            if m.num_updates % checkpoint_every == 0:
                m.save(model_path)
            return True

        resume_cmd = (f"hdpg train --env {env_id} --steps {steps} --out {out} --resume"
                      + (f" --num-envs {num_envs}" if num_envs > 1 else ""))
        try:
            model.learn(steps - model.num_timesteps, progress_bar=not quiet, callback=callback)
        except ForcedStop:
            csv_file.close()
            click.echo(f"\nstopped by a second interrupt, without a new checkpoint; the last "
                       f"one is {model_path} (if any)\nresume with: {resume_cmd}", err=True)
            sys.exit(130)
        except KeyboardInterrupt:
            model.save(model_path)
            csv_file.close()
            write_curve(out)
            click.echo(f"\ninterrupted: checkpoint at {model.num_timesteps} steps saved to "
                       f"{model_path}\nresume with: {resume_cmd}", err=True)
            model.close()
            sys.exit(130)
        except ObservationError as e:
            last = (f"; the last checkpoint is {model_path}" if os.path.isfile(model_path)
                    else "; no checkpoint was written")
            raise click.ClickException(f"{e}{last}") from None
        model.save(model_path)
        csv_file.close()
        write_curve(out)
        click.echo(f"trained {env_id} to {model.num_timesteps} steps: mean return (last 100 "
                   f"episodes) {model.mean_return_100:.1f}; model in {model_path}", err=True)
    except KeyboardInterrupt:  # before training started: nothing to save
        click.echo("\ninterrupted before training started; nothing written beyond config",
                   err=True)
        sys.exit(130)
    finally:
        try:
            env.close()
        except Exception:  # vector env workers already gone (SIGINT reaches them too)
            pass


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return v


def _version():
    from hdpg import __version__
    return __version__
