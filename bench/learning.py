"""Learning results over seeds: train HDPG on an env x seeds, evaluate each final model
deterministically, and summarise the seeds as rliable recommends.

    nice python bench/learning.py --env Walker2d-v4 --dim 1500 --seeds 0 1 2 3 4 \\
        --steps 1000000 --out bench/results/w2d-5s
    python bench/learning.py --summarise bench/results/w2d-5s bench/results/hc-5s

Per seed (``OUT/seed-S/``, a run folder as ``hdpg train`` writes it: model.npz,
progress.csv, config.json, best_model.npz with --eval-every; and run.json,
written last): the final 100-episode training mean, the best 100-episode mean
during the run and the step where (over the rows with 100 episodes behind them,
when there are any), final / best (a run that peaked and collapsed shows < 1;
not defined when the best is <= 0), and a deterministic evaluation of the final
model: --eval-episodes episodes reset with seeds 100, 101, ... in the model's
precision, their mean, lengths and falls (episodes the env ended before its
time limit).

Per task, over the seeds, for the training means and for the evaluation means:
the interquartile mean, ``scipy.stats.trim_mean(x, 0.25)`` (int(0.25 n) seeds
trimmed from each end: 1 of 5, none of 2 or 3), with a 95% percentile bootstrap
interval (``scipy.stats.bootstrap``, 10000 resamples, a fixed generator); rliable's
stratified bootstrap resamples runs within each task, which for one task is the
bootstrap over its seeds. Also the worst seed, the lowest final/best and the
fall rate (falls / evaluation episodes over all seeds).

Writes OUT/bench.json (the settings; a rerun with others is refused),
OUT/seeds.csv (one row per seed), OUT/curves.csv (every seed's progress rows),
OUT/summary.json and OUT/summary.md (a README table row), and prints the
summary. A rerun of the same command skips the finished seeds (run.json) and
resumes an unfinished one from its checkpoint; --summarise OUT... recomputes the
summary from the seed folders without training.
"""
import argparse
import csv
import io
import json
import os
import sys
import time

# The statistics over seeds and the table are the library's (hdpg report prints the same).
from hdpg.report import (BOOTSTRAP, EVAL_SEED, MD_HEADER, format_table, iqm_ci,  # noqa: F401
                         json_safe, markdown_row, notes, over_seeds, seed_summary,
                         task_summary)

CHECKPOINT_EVERY = 10     # updates between checkpoints (a killed seed resumes from one)
SEED_COLUMNS = ["env", "dim", "seed", "steps", "final_mean_100", "best_mean_100", "best_step",
                "final_over_best", "eval_mean", "eval_std", "eval_falls", "eval_episodes",
                "eval_mean_length", "best_periodic_eval", "best_periodic_eval_step", "wall_s"]
CURVE_COLUMNS = ["env", "seed", "env_steps", "wall_s", "episodes", "mean_return_100", "sigma",
                 "eval_return", "eval_std", "eval_falls", "eval_length"]


def file_values(path, env_id):
    """The env's table of a hyperparameter file ({} without a file)."""
    if not path:
        return {}
    from hdpg.config import read_hyperparams
    from hdpg.hyperparams import lookup
    table, values = lookup(read_hyperparams(path), env_id)
    if table is None:
        sys.exit(f"error: {path} has no table for {env_id}")
    return values


def parse_set(items):
    """--set key=value pairs -> dict with values parsed as JSON where possible."""
    out = {}
    for item in items or []:
        k, _, v = item.partition("=")
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


# ------------------------------------------------------------------ training
def run_seed(settings, seed, seed_dir, threads=1):
    """Train (or resume) one seed into ``seed_dir``, evaluate its final model and
    write run.json last. Runs in a worker process; returns run.json's contents."""
    from hdpg import HDPG, kernels
    from hdpg.callbacks import DEFAULT_EVAL_EPISODES, last_wall_s
    from hdpg.env import make_env
    from hdpg.evaluate import evaluate
    from hdpg.fileio import write_json
    from hdpg.runfolder import RunFolder
    kernels.set_num_threads(threads)
    run = RunFolder(seed_dir)
    if run.has_checkpoint():
        model = run.load()
    else:
        run.create(exist_ok=True)
        model = HDPG(settings["env"], dim=settings["dim"], seed=seed, preset=settings["preset"],
                     **settings["overrides"])
        run.write_config(model, settings["steps"], preset=settings["preset"],
                         command=settings["command"])
    try:
        run.train(model, settings["steps"], checkpoint_every=CHECKPOINT_EVERY,
                  eval_every=settings["eval_every"], eval_episodes=DEFAULT_EVAL_EPISODES)
    finally:
        model.close()
    env = make_env(model.env_id)
    try:
        res = evaluate(model.policy(model.config.precision), env, settings["eval_episodes"],
                       EVAL_SEED)
    finally:
        env.close()
    out = dict(env=model.env_id, dim=model.dim, seed=seed, steps=model.num_timesteps,
               precision=model.config.precision, wall_s=last_wall_s(run.progress_path),
               eval=res.to_dict())
    write_json(os.path.join(seed_dir, "run.json"), out)
    return out


def _run_seed_job(settings, seed, seed_dir, threads):
    # In a pool worker: a failure comes back as a value, so one seed does not stop the others.
    try:
        return seed, run_seed(settings, seed, seed_dir, threads), None
    except Exception as e:  # noqa: BLE001 - reported by the driver
        return seed, None, f"{type(e).__name__}: {e}"


def train_seeds(settings, seeds, out, jobs=2, threads=1, log=print):
    """Run the seeds without a run.json in ``out``, ``jobs`` at a time (processes;
    1: in this process). Returns {seed: error message} of the seeds that failed."""
    todo = [s for s in seeds if not os.path.isfile(os.path.join(out, f"seed-{s}", "run.json"))]
    if len(todo) < len(seeds):
        log(f"seeds {sorted(set(seeds) - set(todo))} are finished in {out}; kept")
    jobs_args = [(settings, s, os.path.join(out, f"seed-{s}"), threads) for s in todo]
    failed, t0 = {}, time.perf_counter()

    def done(seed, run, err):
        if err is not None:
            failed[seed] = err
            log(f"seed {seed} failed: {err}")
            return
        ev = run["eval"]
        log(f"seed {seed} done ({time.perf_counter() - t0:.0f} s): eval {ev['mean_return']:.1f} "
            f"over {ev['episodes']} episodes, {ev['falls']} fell")

    if jobs <= 1 or len(todo) <= 1:
        for a in jobs_args:
            done(*_run_seed_job(*a))
        return failed
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    # spawn, not fork: the driver has loaded the kernels (OpenMP) already.
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        for f in as_completed([pool.submit(_run_seed_job, *a) for a in jobs_args]):
            done(*f.result())
    return failed


def check_out(out, settings):
    """Write OUT/bench.json, or check that the one there has the same settings."""
    from hdpg.fileio import write_json
    path = os.path.join(out, "bench.json")
    keys = [k for k in settings if k not in ("command", "report")]  # what the seeds depend on
    if os.path.isfile(path):
        with open(path) as f:
            old = json.load(f)
        diff = [k for k in keys if old.get(k) != settings[k]]
        if diff:
            raise SystemExit(f"{out} holds a run with other settings ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {settings[k]!r} here"
                                         for k in diff) + "); choose another --out")
        return
    os.makedirs(out, exist_ok=True)
    write_json(path, settings)


# ------------------------------------------------------------------ outputs
def _csv_text(columns, rows):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                    for k, v in row.items()})
    return buf.getvalue()


def summarise(out, report=()):
    """Recompute and write OUT's summary files from its seed folders; returns
    (summary, seed rows)."""
    from hdpg.callbacks import read_progress
    from hdpg.fileio import write_json, write_text
    with open(os.path.join(out, "bench.json")) as f:
        settings = json.load(f)
    report = report or settings.get("report", ())
    seed_rows, curves = [], []
    dirs = sorted((d for d in os.listdir(out) if d.startswith("seed-")),
                  key=lambda d: int(d.split("-", 1)[1]))
    for d in dirs:
        path = os.path.join(out, d)
        if not os.path.isfile(os.path.join(path, "run.json")):
            continue  # unfinished
        with open(os.path.join(path, "run.json")) as f:
            run = json.load(f)
        rows = read_progress(os.path.join(path, "progress.csv"))
        seed_rows.append(seed_summary(rows, run, report))
        curves += [dict(r, env=run["env"], seed=run["seed"]) for r in rows]
    if not seed_rows:
        raise SystemExit(f"{out}: no finished seed (seed-S/run.json) to summarise")
    summary = task_summary(settings, seed_rows)
    columns = SEED_COLUMNS + [k for k in seed_rows[0] if k.startswith("at_")]
    write_text(os.path.join(out, "seeds.csv"), _csv_text(columns, seed_rows))
    write_text(os.path.join(out, "curves.csv"), _csv_text(CURVE_COLUMNS, curves))
    write_json(os.path.join(out, "summary.json"), json_safe(summary))
    write_text(os.path.join(out, "summary.md"),
               f"{MD_HEADER}\n{markdown_row(summary)}\n\n{notes(summary)}\n")
    return summary, seed_rows


def eval_best(out, episodes=None):
    """Deterministic evaluation of each finished seed's best_model.npz (the model of
    its best periodic evaluation, which `hdpg train` saves beside model.npz) on the
    episodes the final model was evaluated on (reset seeds EVAL_SEED, ...): is the best
    model a better delivery than the last? Writes OUT/best-eval.json and best-eval.md;
    returns the markdown."""
    from hdpg import HDPG
    from hdpg.env import make_env
    from hdpg.evaluate import evaluate
    from hdpg.fileio import write_json, write_text
    rows = []
    for d in sorted((d for d in os.listdir(out) if d.startswith("seed-")),
                    key=lambda d: int(d.split("-", 1)[1])):
        path = os.path.join(out, d)
        best = os.path.join(path, "best_model.npz")
        if not (os.path.isfile(os.path.join(path, "run.json")) and os.path.isfile(best)):
            continue
        with open(os.path.join(path, "run.json")) as f:
            run = json.load(f)
        n = episodes or run["eval"]["episodes"]
        model = HDPG.load(best)
        env = make_env(model.env_id)
        try:
            res = evaluate(model.policy(model.config.precision), env, n, EVAL_SEED)
        finally:
            env.close()
            model.close()
        rows.append(dict(seed=run["seed"], steps=model.num_timesteps, final=run["eval"],
                         best=res.to_dict()))
    if not rows:
        raise SystemExit(f"{out}: no finished seed with a best_model.npz")
    seeds = [r["seed"] for r in rows]
    final = over_seeds(seeds, [r["final"]["mean_return"] for r in rows])
    best = over_seeds(seeds, [r["best"]["mean_return"] for r in rows])

    def cell(s, key):
        falls = sum(r[key]["falls"] for r in rows)
        total = sum(r[key]["episodes"] for r in rows)
        return (f"**{s['iqm']:.0f}** [{s['ci'][0]:.0f}, {s['ci'][1]:.0f}] | {s['min']:.0f} "
                f"(s{s['min_seed']}) | {falls}/{total} ({falls / total:.0%})")
    md = ["| model delivered | deterministic eval: IQM [95% CI] | worst seed | falls |",
          "|---|---|---|---|",
          f"| model.npz (the last) | {cell(final, 'final')} |",
          f"| best_model.npz (the best periodic evaluation) | {cell(best, 'best')} |", ""]
    md += [f"- seed {r['seed']}: last {r['final']['mean_return']:.1f} "
           f"({r['final']['falls']} fell), best model (saved at step {r['steps']}) "
           f"{r['best']['mean_return']:.1f} ({r['best']['falls']} fell)" for r in rows]
    text = "\n".join(md) + "\n"
    write_json(os.path.join(out, "best-eval.json"), json_safe(dict(final=final, best=best,
                                                                   seeds=rows)))
    write_text(os.path.join(out, "best-eval.md"), text)
    return text


def print_summary(results, file=None):
    """The table of every task, its notes and one line per seed."""
    print(format_table(results), end="", file=file or sys.stdout)


# --------------------------------------------------------------------- main
def parse_args(argv=None):
    from hdpg.callbacks import DEFAULT_EVAL_EVERY
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", help="gymnasium env id (required unless --summarise)")
    ap.add_argument("--dim", type=int, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--set", nargs="*", help="hyperparameter overrides key=value")
    ap.add_argument("--hyperparams", metavar="FILE",
                    help="a hyperparameter file (hdpg tune --out): the env's table, under --set")
    ap.add_argument("--report", type=int, nargs="*", default=[],
                    help="also give each seed's 100-episode mean at these steps (at_STEP)")
    ap.add_argument("--jobs", type=int, default=2, help="seeds trained at once, as processes")
    ap.add_argument("--eval-episodes", type=int, default=10,
                    help="deterministic episodes of each final model (seeds 100, 101, ...)")
    ap.add_argument("--eval-every", type=int, default=DEFAULT_EVAL_EVERY,
                    help="periodic evaluation during training, as hdpg train's (0: none)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", help="output folder")
    ap.add_argument("--summarise", nargs="+", metavar="OUT",
                    help="recompute the summary of these output folders; no training")
    ap.add_argument("--eval-best", nargs="+", metavar="OUT",
                    help="evaluate each seed's best_model.npz of these output folders on the "
                         "final evaluation's episodes (OUT/best-eval.md); no training")
    args = ap.parse_args(argv)
    if args.eval_best:
        return args
    if not args.summarise and not (args.env and args.out):
        ap.error("--env and --out are required (unless --summarise)")
    if args.eval_episodes < 1 or args.jobs < 1 or args.eval_every < 0:
        ap.error("--eval-episodes and --jobs must be >= 1, --eval-every >= 0")
    return args


def main(argv=None):
    args = parse_args(argv)
    if args.eval_best:
        for out in args.eval_best:
            print(f"{out}:\n{eval_best(out)}")
        return 0
    if args.summarise:
        print_summary([summarise(out, args.report) for out in args.summarise])
        return 0
    overrides = {**file_values(args.hyperparams, args.env), **parse_set(args.set)}
    # D from the file (hdpg tune --out writes it) or --set, under --dim, as hdpg train does
    file_dim = overrides.pop("dim", None)
    dim = file_dim if args.dim is None else args.dim
    settings = dict(env=args.env, dim=dim, steps=args.steps, preset=args.preset,
                    overrides=overrides, eval_episodes=args.eval_episodes,
                    eval_every=args.eval_every, report=sorted(args.report),
                    command=[sys.argv[0]] + list(sys.argv[1:] if argv is None else argv))
    check_out(args.out, settings)
    failed = train_seeds(settings, args.seeds, args.out, args.jobs, args.threads)
    print_summary([summarise(args.out)])
    if failed:
        print(f"failed seeds: {sorted(failed)} (rerun the command to retry them)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
