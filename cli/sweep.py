"""``hdpg sweep``: train HDPG over a grid of envs, D, seeds and hyperparameters."""
import json

import click


def parse_seeds(text):
    """'0-9', '0,3,5' or '0-2,7' -> [0, 1, ...]; BadParameter otherwise."""
    seeds = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                i = part.index("-", 1)
                lo, hi = int(part[:i]), int(part[i + 1:])
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise click.BadParameter(f"{text!r}: expected seeds like 0-9 or 0,3,5",
                                     param_hint="--seeds") from None
    if not seeds:
        raise click.BadParameter("no seed given", param_hint="--seeds")
    if len(set(seeds)) != len(seeds):
        raise click.BadParameter(f"{text!r} repeats a seed", param_hint="--seeds")
    return seeds


def parse_param(item):
    """'lr=1e-4,3e-4' -> ('lr', [0.0001, 0.0003]); values parsed as JSON where they can be."""
    key, sep, values = item.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key or not values:
        raise click.BadParameter(f"{item!r}: expected NAME=V1,V2,...", param_hint="--param")
    out = []
    for v in values.split(","):
        v = v.strip()
        try:
            out.append(json.loads(v))
        except ValueError:
            out.append(v)
    return key, out


@click.command("sweep")
@click.option("--env", "envs", multiple=True, required=True,
              help="gymnasium env id (repeat for several).")
@click.option("--dim", "dims", type=click.IntRange(min=1), multiple=True,
              help="Hypervector dimension D (repeat for several) [default: by env].")
@click.option("--seeds", default="0", show_default=True,
              help="Seeds: a range 0-9, a list 0,3,5, or both 0-2,7.")
@click.option("--param", "params", multiple=True, metavar="NAME=V1,V2,...",
              help="Any HDPGConfig field and the values to try (repeat for several fields; "
                   "the grid is their product).")
@click.option("--preset", default="default", show_default=True,
              help="Hyperparameter preset the grid starts from (default or paper).")
@click.option("--steps", type=click.IntRange(min=1), default=300_000, show_default=True,
              help="Env steps per trial.")
@click.option("--out", type=click.Path(file_okay=False), required=True,
              help="Sweep folder: one folder per trial, summary.csv. Rerun the same command "
                   "to resume an interrupted sweep.")
@click.option("--backend", type=click.Choice(["local", "ray"]), default="local",
              show_default=True, help="A local process pool, or Ray Tune (one CPU per trial).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Trials at once on the local pool, or the CPUs of a local Ray instance "
                   "[default: all CPUs].")
@click.option("--address", default=None,
              help="With --backend ray: join this Ray cluster (e.g. auto, or "
                   "ray://HEAD:10001) instead of starting a local instance.")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="Kernel threads per trial.")
@click.option("--dry-run", is_flag=True, help="List the trials (and which are finished), run none.")
def sweep(envs, dims, seeds, params, preset, steps, out, backend, workers, address, threads,
          dry_run):
    """Train HDPG on every combination of a grid and summarise it.

    The grid is ENVs × Ds × PARAM values × SEEDS. Each trial gets a folder in
    --out (params.json, progress.csv, model.npz, result.json) and summary.csv
    has one row per finished trial: final 100-episode mean, steps/s, the time
    to the paper's reward goal, actor and critic update times. A trial is
    finished once its result.json exists; rerunning the command skips those.

    \b
    Examples:
      hdpg sweep --env HalfCheetah-v4 --dim 250 --dim 1000 --dim 4000 --steps 100000 --out sw/dim
      hdpg sweep --env HalfCheetah-v4 --env Walker2d-v4 --seeds 0-9 --out sw/seeds --workers 2
      hdpg sweep --env Walker2d-v4 --param lr=1e-4,3e-4 --param gae_lambda=0.9,0.95 --out sw/lr
      hdpg sweep --env Walker2d-v4 --seeds 0-99 --out sw/many --backend ray --address auto
    """
    from hdpg.sweep import MissingExtra, SweepError, expand_grid, is_done, run_sweep
    if address and backend != "ray":
        raise click.BadParameter("--address needs --backend ray", param_hint="--address")
    seed_list = parse_seeds(seeds)
    grid = dict(parse_param(p) for p in params)
    from hdpg.config import PRESETS, HDPGConfig
    import dataclasses
    fields = {f.name for f in dataclasses.fields(HDPGConfig)}
    for k in grid:
        if k not in fields or k == "dim":
            hint = " (use --dim for D)" if k == "dim" else ""
            raise click.BadParameter(f"unknown hyperparameter {k!r}{hint}", param_hint="--param")
    if preset not in PRESETS:
        raise click.BadParameter(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})",
                                 param_hint="--preset")
    _check_envs(envs)
    try:
        trials = expand_grid(list(envs), seed_list, dims=list(dims) or [None], params=grid,
                             preset=preset)
    except SweepError as e:
        raise click.BadParameter(str(e), param_hint="--param") from None
    if dry_run:
        import os
        for t in trials:
            state = "done" if os.path.isdir(out) and is_done(out, t) else "todo"
            click.echo(f"{state}  {t['id']}")
        click.echo(f"{len(trials)} trials", err=True)
        return
    try:
        rows = run_sweep(trials, out, steps, backend=backend, workers=workers, address=address,
                         threads=threads, log=lambda m: click.echo(m, err=True))
    except MissingExtra as e:
        raise click.ClickException(str(e)) from None
    except SweepError as e:
        raise click.ClickException(str(e)) from None
    except KeyboardInterrupt:
        click.echo("\ninterrupted; finished trials are kept. Resume with the same command.",
                   err=True)
        raise SystemExit(130) from None
    click.echo(f"{len(rows)} trials finished; summary in {out}/summary.csv", err=True)


def _check_envs(envs):
    """Every --env is a known gymnasium id (checked before anything runs)."""
    import gymnasium as gym
    for env_id in envs:
        try:
            gym.spec(env_id)
        except gym.error.Error as e:
            raise click.BadParameter(f"unknown env id {env_id!r} ({e})", param_hint="--env") \
                from None
