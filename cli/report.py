"""``hdpg report``: several run folders (seeds) in one table, per task (env id and D):
the IQM over seeds with a bootstrap interval, the worst seed, final/best and falls
(thin over :mod:`hdpg.report`)."""
import json

import click


class ReportFailed(click.ClickException):
    """A one-line error (no usage text), exit status 2: the input is not usable."""
    exit_code = 2


@click.command("report")
@click.argument("runs", nargs=-1, required=True, metavar="RUN [RUN ...]")
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True,
              help="Deterministic episodes of each final model.npz, for the runs without a "
                   "run.json (bench/learning.py's runs carry their evaluation there).")
@click.option("--seed", type=int, default=100, show_default=True,
              help="Episode i of those evaluations is reset with seed SEED+i "
                   "(bench/learning.py's protocol: 10 episodes, seeds 100..109).")
@click.option("--figure", type=click.Path(dir_okay=False), default=None, metavar="FILE.png",
              help="Also draw every seed's training curve with its periodic evaluations as "
                   "markers, one panel per task (pip install 'hdpg[plot]').")
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object (every task's summary and seed rows) instead of "
                   "the table.")
def report(runs, episodes, seed, figure, as_json):
    """Summarise RUN folders (hdpg train --out), grouped by env id and D.

    Per task, over its seeds: the interquartile mean of the final 100-episode
    training mean and of a deterministic evaluation of each final model, each with
    a 95% percentile bootstrap interval (scipy.stats.trim_mean(x, 0.25),
    scipy.stats.bootstrap, 10000 resamples), the worst seed, the lowest final/best
    (below 1: the run peaked and fell back) and the falls (evaluation episodes the
    env ended before its time limit). The evaluation is the run's run.json when it
    has one, else its model.npz played now (--episodes, --seed), in the model's
    precision; nothing is written into the run folders.

    \b
    Examples:
      hdpg report runs/Walker2d-v5-d1500-s*
      hdpg report runs/hc-s0 runs/hc-s1 runs/hc-s2 --figure hc.png
      hdpg report bench/results/w2d-5s/seed-* --json
    """
    import os

    from hdpg.report import ReportError, load_run
    from hdpg.report import report as make_report
    seen = {}
    for path in runs:
        key = os.path.realpath(path)
        if key in seen:
            raise ReportFailed(f"{path}: given twice (as {seen[key]} too)")
        seen[key] = path
    if figure:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise ReportFailed("--figure needs matplotlib: pip install 'hdpg[plot]'") from None
    try:
        loaded = [load_run(p) for p in runs]
        text, tasks = make_report(loaded, episodes, seed,
                                  log=None if as_json else lambda m: click.echo(m, err=True))
        if figure:
            from hdpg.report import write_figure
            try:
                write_figure(loaded, figure)
            except OSError as e:
                raise ReportFailed(f"--figure {figure}: {e.strerror or e}") from None
    except ReportError as e:
        raise ReportFailed(str(e)) from None
    if as_json:
        click.echo(json.dumps({"tasks": tasks}))
    else:
        click.echo(text, nl=False)
        if figure:
            click.echo(f"figure written to {figure}", err=True)
