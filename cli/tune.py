"""``hdpg tune``: search HDPG's hyperparameters for an env with Optuna (hdpg.tune)."""
import json
import os

import click

from ._options import env_options, make_env_or_fail


@click.command("tune")
@click.option("--env", "env_id", required=True, help="gymnasium env id (or module:EnvId).")
@env_options
@click.option("--dim", type=click.IntRange(min=1), default=None,
              help="Hypervector dimension D [default: by env].")
@click.option("--trials", type=click.IntRange(min=0), required=True,
              help="Trials to add to the study in this call (0: none, e.g. to re-rank).")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Trials at once: processes on this machine, or Ray tasks with --address.")
@click.option("--steps", type=click.IntRange(min=1), default=1_000_000, show_default=True,
              help="Env steps per seed of a trial.")
@click.option("--seeds", type=click.IntRange(min=1), default=3, show_default=True,
              help="Seeds per trial (0..K-1); the objective is the IQM over them.")
@click.option("--objective", type=click.Choice(["train", "eval"]), default="train",
              show_default=True, help="train: the final 100-episode training mean; eval: the "
              "final deterministic evaluation.")
@click.option("--evaluations", type=click.IntRange(min=1), default=5, show_default=True,
              help="Deterministic evaluations per seed (what the pruner judges).")
@click.option("--eval-episodes", type=click.IntRange(min=1), default=5, show_default=True,
              help="Episodes per evaluation.")
@click.option("--dir", "folder", type=click.Path(file_okay=False), default=os.path.join(
              "runs", "tune"), show_default=True,
              help="Where the default storage and the trials' run folders go "
                   "(DIR/STUDY/trial-NNNN/seed-S).")
@click.option("--storage", default=None,
              help="Optuna RDB URL [default: sqlite:///DIR/ENV.db]; for a cluster a server "
                   "database, e.g. postgresql://user:pw@host/db.")
@click.option("--study", "study_name", default=None,
              help="Study name [default: ENV-dD-STEPS-xK]. The same storage and study: the "
                   "trials are added to it.")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Write the best trial's hyperparameters here (the per-env file format "
                   "that `hdpg train --hyperparams FILE` reads).")
@click.option("--rerank", type=click.IntRange(min=0), default=0, show_default=True,
              help="Then train the K best finished trials, and the env's defaults beside "
                   "them, on --rerank-seeds more seeds, rank them on those seeds alone, and "
                   "write the re-ranked best to --out (the study's seeds flatter its best).")
@click.option("--rerank-seeds", type=click.IntRange(min=1), default=None,
              help="Seeds --seeds.. of the re-ranking [default: up to ten seeds in all].")
@click.option("--sampler", type=click.Choice(["tpe", "random"]), default="tpe",
              show_default=True)
@click.option("--pruner", type=click.Choice(["median", "none"]), default="median",
              show_default=True)
@click.option("--startup-trials", type=click.IntRange(min=0), default=5, show_default=True,
              help="Trials before TPE models the results and before the pruner prunes.")
@click.option("--prune-after", type=click.IntRange(min=0), default=None,
              help="Env steps of the first seed before the pruner may stop a trial "
                   "[default: its first evaluation]. Walker2d's first evaluations do not rank "
                   "trials (docs/experiments.md): give it a few.")
@click.option("--sampler-seed", type=int, default=0, show_default=True,
              help="Seed of the sampler's draws.")
@click.option("--space", "space_file", type=click.Path(dir_okay=False), default=None,
              help="Search space file (TOML: [name] with low, high, log, or choices) "
                   "[default: docs/experiments.md's table].")
@click.option("--address", default=None,
              help="Run the trials as tasks on the Ray cluster at this address (auto, "
                   "ray://HEAD:10001; 'local' starts a local instance); needs hdpg[ray].")
@click.option("--json", "as_json", is_flag=True, help="Print the study as one JSON object.")
def tune(env_id, env_kwargs, gym_packages, dim, trials, jobs, steps, seeds, objective,
         evaluations, eval_episodes, folder, storage, study_name, out, rerank, rerank_seeds,
         sampler, pruner, startup_trials, prune_after, sampler_seed, space_file, address,
         as_json):
    """Search HDPG's hyperparameters for ENV with Optuna, in a study that lasts.

    Each trial trains --seeds seeds for --steps steps; one line per finished trial
    (its value, its parameters, the best so far), then a table of the study. A
    second call with the same --storage and --study adds trials; a killed call
    loses no finished trial. `optuna-dashboard URL` shows the study. --rerank K
    trains the K best and the defaults on more seeds and chooses among them there.

    \b
    Examples:
      hdpg tune --env Pendulum-v1 --trials 20 --jobs 2 --steps 50000 --seeds 2 --out best.toml
      hdpg train --env Pendulum-v1 --hyperparams best.toml
      hdpg tune --env Pendulum-v1 --trials 0 --steps 50000 --seeds 2 --rerank 3 --out best.toml
      hdpg tune --env Hopper-v4 --trials 50 --steps 300000 --storage postgresql://h/db \\
          --address auto --jobs 16
    """
    from hdpg.config import HDPGConfig
    from hdpg.errors import MissingExtra, TuneError
    from hdpg.hyperparams import dumps
    from hdpg.rerank import format_reranking, rerank as rerank_study
    from hdpg.search_space import DEFAULT_SPACE, check_space, read_space
    from hdpg.tune import TuneSpec, best_hyperparams, format_table, run_study, summary
    if trials == 0 and rerank == 0:
        raise click.BadParameter("0 trials and no --rerank: nothing to do", param_hint="--trials")
    more = rerank_seeds or max(1, 10 - seeds)
    make_env_or_fail(env_id, 1, env_kwargs).close()  # an unknown env fails before the study
    dim_used = HDPGConfig(dim=dim).dim_for(env_id)
    name = env_id.rpartition(":")[2].replace("/", "_")
    study_name = study_name or f"{name}-d{dim_used}-{steps}-x{seeds}"
    storage = storage or f"sqlite:///{os.path.join(folder, name)}.db"
    if out is not None:
        _check_out(out)
    try:
        space = read_space(space_file) if space_file else check_space(DEFAULT_SPACE)
        spec = TuneSpec(env=env_id, steps=steps, seeds=seeds, storage=storage,
                        study=study_name, folder=os.path.join(folder, study_name), dim=dim,
                        objective=objective, evaluations=evaluations,
                        eval_episodes=eval_episodes, space=space, sampler=sampler,
                        pruner=pruner, startup_trials=startup_trials, prune_after=prune_after,
                        seed=sampler_seed,
                        env_kwargs=env_kwargs)
        click.echo(f"study {study_name} in {storage}: {trials} trials, {jobs} at a time, "
                   f"{seeds} seeds x {steps} steps each", err=True)
        study = run_study(spec, trials, jobs, address)
        ranked = rerank_study(spec, rerank, more, jobs, address) if rerank else None
    except (TuneError, MissingExtra) as e:
        raise click.ClickException(str(e)) from None
    except KeyboardInterrupt:
        click.echo(f"\ninterrupted; the finished trials and re-ranking seeds are in "
                   f"{storage} (study {study_name}): rerun to add more", err=True)
        raise SystemExit(130) from None
    s = summary(study, spec)
    chosen = s["best"]
    if ranked is not None:
        s["reranking"] = ranked
        chosen = ranked[0] if ranked[0]["value"] is not None else None
    if out is not None and chosen is not None:
        if ranked is None:
            what = f"the best trial ({chosen['number']}, value {chosen['value']:.1f})"
        else:
            what = (f"the re-ranked best trial ({chosen['number']}: {chosen['value']:.1f} on "
                    f"seeds {seeds}..{seeds + more - 1}, "
                    f"{chosen['study_value']:.1f} on the study's)")
        header = (f"hdpg tune: {what} of study {study_name} in {storage}\n"
                  f"({seeds} seeds x {steps} steps, objective {objective}). Train with:\n"
                  f"  hdpg train --env {env_id} --hyperparams {out}")
        from hdpg.fileio import write_text
        write_text(out, dumps(best_hyperparams(s, spec, chosen), header))
    if as_json:
        click.echo(json.dumps(s, default=str))
        return
    click.echo(format_table(s))
    if ranked is not None:
        click.echo(f"\nre-ranked on seeds {seeds}..{seeds + more - 1} (ranked on them "
                   f"alone; * the env's defaults):")
        click.echo(format_reranking(ranked, spec))
    if chosen is None:
        click.echo("no trial has finished yet" if ranked is None else
                   "the re-ranking is not complete (a seed failed)", err=True)
    else:
        label = "best" if ranked is None else "re-ranked best"
        click.echo(f"{label}: trial {chosen['number']}, {chosen['value']:.1f}"
                   + (f"; written to {out}" if out else ""), err=True)


def _check_out(out):
    """--out may replace a file that hdpg tune wrote, nothing else (no silent overwrite)."""
    if not os.path.exists(out):
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise click.BadParameter(f"{parent} is not a folder", param_hint="--out")
        return
    try:
        with open(out, encoding="utf-8") as f:
            first = f.readline()
    except (OSError, UnicodeDecodeError):
        first = ""
    if not first.startswith("# hdpg tune:"):
        raise click.BadParameter(f"{out} exists and was not written by hdpg tune; choose "
                                 f"another file", param_hint="--out")
